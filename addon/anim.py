"""The one place that knows how Blender stores keyframes (Blender 4.2 - 4.3 vs 4.4+ / 5.x).

* Blender 4.4 and later use *slotted actions*: an action has slots (one per animated data-block)
  and layers / strips whose channelbags hold the F-curves; ``Action.fcurves`` is gone in 5.0.
  Here one action animates a whole import, with one slot per animated data-block.
* Blender 4.2 - 4.3 have the legacy flat ``Action.fcurves``; an action animates whatever uses
  it, so every object gets an action of its own.

Keys are written in bulk: ``keyframe_points.add(n)`` then ``foreach_set('co', ...)`` and
``foreach_set('interpolation', ...)``, then ``fcurve.update()``.
"""
from __future__ import annotations

from typing import Iterable, List, Sequence, Tuple

import bpy

from .convert import Channel


def uses_slotted_actions() -> bool:
    """True on Blender 4.4+, where actions have slots, layers, strips and channelbags."""
    return bpy.app.version >= (4, 4, 0)


def _interpolation_value(name: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items[name].value


def _ensure_channelbag(action, slot):
    """The channelbag of ``slot`` on the action's first layer / keyframe strip (created if needed).

    ``bpy_extras.anim_utils.action_ensure_channelbag_for_slot`` does this on 5.0+, but 4.4 / 4.5
    lack it, so it is spelled out here.
    """
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


def _write_channel(fcurves, channel: Channel) -> None:
    fc = fcurves.new(channel.data_path, index=channel.index,
                     **_group_kwarg(fcurves, channel.group))
    n = len(channel.frames)
    if n:
        fc.keyframe_points.add(n)
        fc.keyframe_points.foreach_set("co", channel.co())
        fc.keyframe_points.foreach_set("interpolation",
                                       [_interpolation_value(channel.interpolation)] * n)
    fc.update()


def _group_kwarg(fcurves, group: str) -> dict:
    # 5.0's channelbag ``fcurves.new`` takes ``group_name``, 4.4 / 4.5's takes none, the legacy
    # ``Action.fcurves.new`` takes ``action_group``: ask the function's RNA which one it has.
    params = fcurves.bl_rna.functions["new"].parameters.keys()
    for key in ("group_name", "action_group"):
        if group and key in params:
            return {key: group}
    return {}


def animate_objects(action_name: str,
                    items: Iterable[Tuple["bpy.types.Object", Sequence[Channel]]],
                    created: List["bpy.types.Action"]) -> None:
    """Key every object of ``items`` with its channels.

    Parameters
    ----------
    action_name : str
        Name of the new action (4.4+: the one shared action; 4.2-4.3: the prefix of one action
        per object, ``"<action_name>.<object name>"``).
    items : iterable of (ID, sequence of Channel)
        Data-blocks without animation data (objects, or e.g. camera data: the slot / action
        ID type follows ``ID.id_type``) and the F-curves to create on them.
    created : list
        Every action this function creates is appended as soon as it exists, so a caller can
        remove them if anything fails midway.
    """
    if uses_slotted_actions():
        action = bpy.data.actions.new(action_name)
        created.append(action)
        for obj, channels in items:
            slot = action.slots.new(id_type=obj.id_type, name=obj.name)
            adt = obj.animation_data_create()
            adt.action = action
            adt.action_slot = slot
            bag = _ensure_channelbag(action, slot)
            for ch in channels:
                _write_channel(bag.fcurves, ch)
    else:  # Blender 4.2 - 4.3: legacy flat actions
        for obj, channels in items:
            action = bpy.data.actions.new(f"{action_name}.{obj.name}")
            created.append(action)
            action.id_root = obj.id_type
            adt = obj.animation_data_create()
            adt.action = action
            for ch in channels:
                _write_channel(action.fcurves, ch)


def object_fcurves(obj) -> list:
    """The F-curves animating ``obj`` (empty list when it has none), on any supported Blender."""
    adt = obj.animation_data
    if adt is None or adt.action is None:
        return []
    if uses_slotted_actions():
        from bpy_extras.anim_utils import action_get_channelbag_for_slot

        bag = action_get_channelbag_for_slot(adt.action, adt.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(adt.action.fcurves)


def fcurve_keys(fcurve) -> "numpy.ndarray":  # noqa: F821
    """(n, 2) array of a F-curve's keyframe (frame, value) pairs, read in bulk."""
    import numpy as np

    n = len(fcurve.keyframe_points)
    flat = np.empty(2 * n)
    fcurve.keyframe_points.foreach_get("co", flat)
    return flat.reshape(n, 2)
