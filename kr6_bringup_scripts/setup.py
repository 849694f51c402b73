from setuptools import find_packages, setup

package_name = "kr6_bringup_scripts"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/layouts", ["layouts/kr6_live.json"]),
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
            "kr6_record = kr6_bringup_scripts.bag.recorder:main",
            "kr6_replay = kr6_bringup_scripts.bag.player:main",
            "foxglove_bridge = kr6_bringup_scripts.foxglove_bridge:main",
        ],
    },
)
