"""Build step of the package (the configuration is in pyproject.toml): puts
``tendonlab-gymnasium.pth`` at the top of the installed packages, so that Python runs
:func:`tendonlab.gym_plugin.install_import_hook` at start-up and ``gymnasium.make("tendonlab/...")``
works without importing tendonlab first (Gymnasium 1.x reads no plugin entry points)."""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

PTH = "tendonlab-gymnasium.pth"
SOURCE = Path(__file__).resolve().parent / "src" / PTH


class BuildPyWithPth(build_py):
    """build_py that also copies the .pth file to the root of the build (the wheel's root)."""

    def run(self):
        super().run()
        self.copy_file(str(SOURCE), str(Path(self.build_lib) / PTH), preserve_mode=False)

    def get_outputs(self, include_bytecode=True):
        return [*super().get_outputs(include_bytecode), str(Path(self.build_lib) / PTH)]


setup(cmdclass={"build_py": BuildPyWithPth})
