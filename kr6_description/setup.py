from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

package_name = "kr6_description"


def _tree(root: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing every file below ``root`` under share/<package>/."""
    entries: dict[str, list[str]] = {}
    for path in sorted(Path(root).rglob("*")):
        if path.is_file():
            entries.setdefault(f"share/{package_name}/{path.parent}", []).append(str(path))
    return list(entries.items())


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"": ["params/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/params", glob("kr6_description/params/*.yaml")),
        *_tree("moveit_config/kr6_2_moveit_config"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="kr6 developers",
    maintainer_email="kr6@example.com",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "robot_state_publisher = kr6_description.robot_state_publisher:main",
        ],
    },
)
