"""The Blender add-on that ``imurig blender-addon`` packs into an installable zip.

``addon.py`` runs inside Blender (it imports ``bpy``), never in imurig's own process: it is
shipped as a file and read as text by :mod:`imurig.commands.blender_addon`. It calls the
``imurig`` command as a subprocess, so Blender's Python needs none of imurig's dependencies.
"""

ADDON_MODULE = "imurig_blender"  # the add-on's module name inside Blender
