import os
import sys
from glob import glob
from pathlib import Path

from setuptools import Extension, find_packages, setup

package_name = "kr6_description"
#: Header packages the relay's rcl calls include (include/<package>/ of a ROS prefix).
RCL_HEADERS = ("rcl", "rcutils", "rmw", "rosidl_runtime_c", "rosidl_typesupport_interface",
               "rosidl_dynamic_typesupport", "type_description_interfaces", "service_msgs",
               "builtin_interfaces", "rcl_yaml_param_parser")


def _ros_prefix() -> Path:
    """The prefix whose rcl the relay builds against: the first of AMENT_PREFIX_PATH and
    this Python's prefix (the pip-installed Jazzy) that has rcl's headers."""
    candidates = [*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix]
    for prefix in filter(None, candidates):
        if (Path(prefix) / "include/rcl/rcl/rcl.h").is_file():
            return Path(prefix)
    raise RuntimeError("no rcl headers (include/rcl/rcl/rcl.h) in AMENT_PREFIX_PATH or "
                       f"{sys.prefix}: install ROS 2 Jazzy's rclpy first (./kr6 setup)")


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
    # robot_state_publisher's /joint_states -> /tf relay in C, on rcl: _rcl_io.c says why.
    ext_modules=[Extension(
        "kr6_description._rcl_io", ["kr6_description/_rcl_io.c"],
        include_dirs=[str(_ros_prefix() / "include" / h) for h in RCL_HEADERS],
        library_dirs=[str(_ros_prefix() / "lib")],
        runtime_library_dirs=[str(_ros_prefix() / "lib")],
        libraries=["rcl", "rmw", "rcutils"],
        extra_compile_args=["-O2", "-fno-fast-math", "-ffp-contract=off"])],
    install_requires=["setuptools"],
    zip_safe=False,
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
