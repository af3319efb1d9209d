"""Put the package's executables where ``ros2 run`` looks for them: ``<prefix>/lib/ftrm_ros/``.

colcon honours ``setup.cfg``'s ``install_scripts`` and needs none of this. A plain ``pip install``
(what ``make setup`` does inside the virtual environment) puts console scripts into ``bin/``
only, and an editable install skips ``data_files``. So this

- writes one small launcher per console script of the ``ftrm_ros`` distribution into
  ``<sys.prefix>/lib/ftrm_ros/``, each running the same entry point with this interpreter;
- links the ament index marker, ``package.xml`` and ``config/`` of the source tree into
  ``<sys.prefix>/share/`` exactly where ``setup.py``'s ``data_files`` put them under colcon.

Run it as ``python -m ftrm_ros._ament_install`` after ``pip install``.
"""
from __future__ import annotations

import os
import sys
from importlib.metadata import distribution
from pathlib import Path

PACKAGE = "ftrm_ros"

LAUNCHER = """#!{python}
# Launcher written by ftrm_ros._ament_install so that `ros2 run {package} {name}` finds it.
import sys
from {module} import {attr}

if __name__ == "__main__":  # worker processes (spawn) re-import this file
    sys.exit({attr}())
"""


def install(prefix: Path | None = None) -> list[Path]:
    """Write one launcher per console script into ``<prefix>/lib/ftrm_ros`` and return them."""
    prefix = Path(sys.prefix if prefix is None else prefix)
    target_dir = prefix / "lib" / PACKAGE
    target_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for entry in distribution(PACKAGE).entry_points:
        if entry.group != "console_scripts":
            continue
        module, _, attr = entry.value.partition(":")
        path = target_dir / entry.name
        path.write_text(LAUNCHER.format(python=sys.executable, package=PACKAGE,
                                        name=entry.name, module=module, attr=attr))
        os.chmod(path, 0o755)
        written.append(path)
    return written


def link_share(source_root: Path, prefix: Path | None = None) -> list[Path]:
    """Link the ament index marker, package.xml and config/ of ``source_root`` under ``share/``."""
    prefix = Path(sys.prefix if prefix is None else prefix)
    links = {
        prefix / "share/ament_index/resource_index/packages" / PACKAGE: source_root / "resource" / PACKAGE,
        prefix / "share" / PACKAGE / "package.xml": source_root / "package.xml",
        prefix / "share" / PACKAGE / "config": source_root / "config",
    }
    for link, target in links.items():
        link.parent.mkdir(parents=True, exist_ok=True)
        if link.is_symlink() or link.is_file():
            link.unlink()
        link.symlink_to(target.resolve())
    return list(links)


def main() -> int:
    source_root = Path(__file__).resolve().parent.parent
    for path in link_share(source_root) + install():
        print(f"installed {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
