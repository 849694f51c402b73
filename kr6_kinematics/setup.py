from setuptools import Extension, find_packages, setup

package_name = "kr6_kinematics"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"": ["programs/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # The IK branch enumeration in C: no fused multiply-adds and glibc's sin/cos/atan2,
    # as in Python's math module, so that it matches ik.py's reference bit for bit.
    ext_modules=[Extension("kr6_kinematics._ik_kernel", ["kr6_kinematics/_ik_kernel.c"],
                           extra_compile_args=["-O2", "-ffp-contract=off", "-fno-builtin",
                                               "-fno-fast-math"])],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="kr6 developers",
    maintainer_email="kr6@example.com",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={
        "console_scripts": [
            "kinematics_server = kr6_kinematics.kinematics_server:main",
            "motion_server = kr6_kinematics.motion_server:main",
        ],
    },
)
