from setuptools import Extension, find_packages, setup

package_name = "kr6_dynamics"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    # sim_robot's physics step in C (ABA, RNEA, the integrators): physics.py says why.
    ext_modules=[Extension("kr6_dynamics._physics_kernel",
                           ["kr6_dynamics/_physics_kernel.c"],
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
            "dynamics_server = kr6_dynamics.dynamics_server:main",
            "sim_robot = kr6_dynamics.sim_robot:main",
        ],
    },
)
