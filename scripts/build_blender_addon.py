"""Zip blender/warpcage_blender/ into an installable Blender add-on.

    python scripts/build_blender_addon.py [-o dist/warpcage_blender-0.3.0.zip]

The zip holds the folder ``warpcage_blender/`` (``__init__.py`` with ``bl_info``, and
``blender_manifest.toml``): install it in Blender with Edit > Preferences > Add-ons > Install from
Disk. The add-on imports ``warpcage``, which goes into Blender's Python beforehand (warpcage is not
on PyPI: ``<blender python> -m pip install .`` in the clone, or a wheel built there). Prints the
zip's path.
"""

from __future__ import annotations

import argparse
import os
import re
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ADDON = ROOT / "blender" / "warpcage_blender"


def version() -> str:
    """The add-on's version, from its manifest."""
    return re.search(r'^version = "([^"]+)"', (ADDON / "blender_manifest.toml").read_text(), re.M).group(1)


def build(output: str | os.PathLike | None = None) -> Path:
    """Write the add-on's zip (default ``dist/warpcage_blender-VERSION.zip``) and return its path."""
    output = Path(output) if output else ROOT / "dist" / f"warpcage_blender-{version()}.zip"
    output.parent.mkdir(parents=True, exist_ok=True)
    files = sorted(p for p in ADDON.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    tmp = output.with_name(f".{output.name}.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in files:
            archive.write(path, Path(ADDON.name) / path.relative_to(ADDON))
    os.replace(tmp, output)
    return output


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", help="the zip to write (default dist/warpcage_blender-VERSION.zip)")
    print(build(parser.parse_args().output))


if __name__ == "__main__":
    main()
