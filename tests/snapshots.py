"""Folder snapshots, to check that a failed run or write leaves the disk as it was."""

from __future__ import annotations

import os


def folder_snapshot(folder) -> dict:
    """Every file under ``folder`` with its bytes, to compare before and after an operation."""
    out = {}
    for root, _, files in os.walk(folder):
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as handle:
                out[os.path.relpath(path, folder)] = handle.read()
    return out
