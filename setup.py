"""Build step: copy the repository's shipped top-level files into the wheel's rollcan/data/.

Everything else is in pyproject.toml. `rollcan.resources.SHIPPED` lists the folders and
patterns; in a clone (editable install) rollcan reads the same files where they are.
"""

import runpy
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent
SHIPPED = runpy.run_path(str(HERE / "rollcan" / "resources.py"))["SHIPPED"]


class BuildPyWithData(build_py):
    """build_py that also copies the SHIPPED files, as real files, into rollcan/data/."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return  # an editable install reads them from the checkout
        target = Path(self.build_lib) / "rollcan" / "data"
        for folder, patterns in SHIPPED.items():
            for pattern in patterns:
                for source in sorted((HERE / folder).glob(pattern)):
                    if not source.is_file():
                        continue
                    dest = target / source.relative_to(HERE)
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    # copyfile follows a symlink: the wheel gets its target's bytes.
                    shutil.copyfile(source, dest)


setup(cmdclass={"build_py": BuildPyWithData})
