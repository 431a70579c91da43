"""Build hook: the wheel carries the repository's web/, scenarios/ and xml_routes/ as package data.

The three folders stay at the top of the repository (the layout is fixed); build_py copies them
into the built package as uastb/_data/<name>, where uastb.resources finds them through
importlib.resources. Editable installs get no copies: they read the folders in the checkout.
Everything else about the build is in pyproject.toml.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
DATA_DIRS = ("web", "scenarios", "xml_routes")  # = uastb.resources.DATA_DIRS
_IGNORE = shutil.ignore_patterns("__pycache__", "*.py[co]", ".gitkeep", ".DS_Store")


class build_py_with_data(build_py):
    """build_py that also copies the top-level data folders into uastb/_data/."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib) / "uastb" / "_data"
        for name in DATA_DIRS:
            source = ROOT / name
            if not source.is_dir():
                raise FileNotFoundError(f"{source} is missing: the wheel needs it as package data")
            shutil.rmtree(target / name, ignore_errors=True)
            shutil.copytree(source, target / name, ignore=_IGNORE)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        outputs = super().get_outputs(include_bytecode)
        target = Path(self.build_lib) / "uastb" / "_data"
        if target.is_dir():
            outputs += [str(p) for p in target.rglob("*") if p.is_file()]
        return outputs


setup(cmdclass={"build_py": build_py_with_data})
