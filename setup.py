"""Build step of the package (the configuration is in pyproject.toml): puts
``tendonlab-gymnasium.pth`` at the top of the installed packages, so that Python runs
:func:`tendonlab.gym_plugin.install_import_hook` at start-up and ``gymnasium.make("tendonlab/...")``
works without importing tendonlab first (Gymnasium 1.x reads no plugin entry points), in a
regular install (``pip install .``) and in an editable one (``pip install -e .``)."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.editable_wheel import editable_wheel

PTH = "tendonlab-gymnasium.pth"
SOURCE = Path(__file__).resolve().parent / "src" / PTH


class BuildPyWithPth(build_py):
    """build_py that also copies the .pth file to the root of the build (the wheel's root)."""

    def run(self):
        super().run()
        self.copy_file(str(SOURCE), str(Path(self.build_lib) / PTH), preserve_mode=False)

    def get_outputs(self, include_bytecode=True):
        return [*super().get_outputs(include_bytecode), str(Path(self.build_lib) / PTH)]


class EditableWheelWithPth(editable_wheel):
    """editable_wheel that also puts the .pth file at the root of the editable wheel: setuptools
    writes only its own path file there, so `pip install -e .` would otherwise register no ids."""

    def _install_namespaces(self, installation_dir, pth_prefix):
        # Called with the unpacked wheel's root before the wheel is written: the one place an
        # editable build lets a file land beside setuptools' own __editable__ .pth.
        super()._install_namespaces(installation_dir, pth_prefix)
        shutil.copy(SOURCE, Path(installation_dir) / PTH)


setup(cmdclass={"build_py": BuildPyWithPth, "editable_wheel": EditableWheelWithPth})
