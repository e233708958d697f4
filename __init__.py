"""MonoKinetics: 3D human motion, joint torques and ground reaction forces from one video.

This file is Blender's entry point for the extension (``blender_manifest.toml`` sits beside it).
Blender imports this directory as the package ``bl_ext.<repository>.monokinetics``; nothing here
imports ``bpy`` at module level, so the package (and its pure-numpy ``core``) also imports in a
plain Python interpreter.  :func:`register` / :func:`unregister` import the Blender layer
(``addon``) only when Blender calls them.

Layout: ``core/`` is the science (numpy only, never bpy), ``addon/`` everything that touches
Blender, ``addon/batch.py`` the headless entry point (``blender -b --python addon/batch.py -- ...``).
"""


def register():
    """Register the add-on's classes (called by Blender when the extension is enabled)."""
    from . import addon

    addon.register()


def unregister():
    """Unregister everything :func:`register` registered, in reverse order."""
    from . import addon

    addon.unregister()
