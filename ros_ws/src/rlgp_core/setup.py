from setuptools import find_packages, setup

package_name = "rlgp_core"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="R-LGP developers",
    maintainer_email="rlgp-dev@example.com",
    description="R-LGP core: errors, input files, robot model, world model, scene generators (no ROS, no pybullet).",
    license="Apache-2.0",
)
