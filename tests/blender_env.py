"""Blender (``bpy``) started for tests/test_blender.py, before any other test module loads.

bpy must load before pymeshlab: both bring Embree, and bpy fails to load beside pymeshlab's older
one. Blender's user folders go to a temporary place first, so that the add-on the tests install
lands there and not in the user's own Blender. tests/conftest.py imports this module where bpy
is installed.
"""

from __future__ import annotations

import os
import tempfile

USER = tempfile.mkdtemp(prefix="warpcage-blender-")
os.environ.setdefault("BLENDER_USER_SCRIPTS", os.path.join(USER, "scripts"))
os.environ.setdefault("BLENDER_USER_RESOURCES", os.path.join(USER, "resources"))

import bpy  # noqa: E402,F401
