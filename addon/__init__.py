"""Everything of MonoKinetics that touches Blender.

Modules
-------
``convert``     the scene boundary: pixel / unit / axis / frame mapping, import plans (numpy only).
``anim``        keyframes in bulk, hiding Blender 4.2-4.3 vs 4.4+/5.x action APIs.
``build``       creates collections, objects and actions from a plan, all or nothing.
``properties``  ``scene.monokinetics`` and the add-on preferences.
``operators``   ``monokinetics.run`` (tracks -> pipeline -> bake; modal with progress and Esc),
                ``monokinetics.import_tracks``, ``monokinetics.import_mocap``,
                ``monokinetics.bake_result``, ``monokinetics.rebake``,
                ``monokinetics.reset_settings``, ``monokinetics.export_csv`` / ``export_opensim``.
``bake_plan``   every number of a result bake (numpy only).
``bake``        bakes a ``core.result.Result`` into one collection, all or nothing.
``ui``          the sidebar panel (View3D > Sidebar > MonoKinetics): inputs, Model and Run, Result.
``batch``       headless entry point: ``blender -b --python addon/batch.py -- --help``.

Registration is one explicit ``classes`` tuple; :func:`unregister` mirrors :func:`register`.
Enabling imports only this package's Blender layer: ``core`` (numpy, the pipeline) is imported
inside the operators when they run.
"""
from __future__ import annotations

import bpy

from . import operators, properties, ui

classes = (
    properties.MONOKINETICS_PG_scene,
    properties.MONOKINETICS_preferences,
    operators.MONOKINETICS_OT_run,
    operators.MONOKINETICS_OT_rebake,
    operators.MONOKINETICS_OT_reset_settings,
    operators.MONOKINETICS_OT_import_tracks,
    operators.MONOKINETICS_OT_import_mocap,
    operators.MONOKINETICS_OT_bake_result,
    operators.MONOKINETICS_OT_export_csv,
    operators.MONOKINETICS_OT_export_opensim,
    ui.MONOKINETICS_PT_main,
    ui.MONOKINETICS_PT_run,
    ui.MONOKINETICS_PT_result,
)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    _register_classes()
    properties.register_scene_property()
    bpy.types.TOPBAR_MT_file_import.append(operators.menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(operators.menu_import)
    properties.unregister_scene_property()
    _unregister_classes()
