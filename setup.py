"""Package discovery for nyud.

One import namespace, four source folders: ``nyud/`` installs as ``nyud``, and the sibling
folders ``metrics/``, ``baselines/`` and ``leaderboard/`` install as ``nyud.metrics``,
``nyud.baselines`` and ``nyud.leaderboard``. Sub-packages are discovered below each folder, so
adding one needs no change here. No top-level ``metrics``/``baselines``/``leaderboard`` is installed.
"""

from setuptools import find_packages, setup

SOURCE_FOLDERS = {
    "nyud": "nyud",
    "nyud.metrics": "metrics",
    "nyud.baselines": "baselines",
    "nyud.leaderboard": "leaderboard",
}
DATA_PATTERNS = ["*.tsv", "*.csv", "*.json", "*.txt", "*.md", "*.html", "*.css", "*.js", "*.mat"]

packages: list[str] = []
package_dir: dict[str, str] = {}
for package, folder in SOURCE_FOLDERS.items():
    package_dir[package] = folder
    packages.append(package)
    for sub in find_packages(folder):
        packages.append(f"{package}.{sub}")
        package_dir[f"{package}.{sub}"] = f"{folder}/{sub.replace('.', '/')}"

setup(
    packages=packages,
    package_dir=package_dir,
    package_data={package: DATA_PATTERNS for package in packages},
    include_package_data=True,
)
