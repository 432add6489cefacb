import os

from setuptools import find_packages, setup

package_name = "rlgp_bringup_scripts"


def tree_data_files(*folders: str) -> list[tuple[str, list[str]]]:
    """Install each folder below share/<package>/ with its sub-folders, which setuptools does not do by itself."""
    entries = []
    for folder in folders:
        for directory, _, file_names in sorted(os.walk(folder)):
            if file_names:
                entries.append(
                    (
                        os.path.join("share", package_name, directory),
                        [os.path.join(directory, name) for name in sorted(file_names)],
                    )
                )
    return entries


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *tree_data_files("launch"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="R-LGP developers",
    maintainer_email="rlgp-dev@example.com",
    description="R-LGP bring-up: pybullet stand-in HSR node, launch file, demo and benchmark entry points.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "demo = rlgp_bringup_scripts.demo:main",
            "bench_reachability = rlgp_bringup_scripts.bench_reachability:main",
            "bench_executor = rlgp_bringup_scripts.bench_executor:main",
            "sim_robot = rlgp_bringup_scripts.sim_robot_node:main",
            "sim_hsr = rlgp_bringup_scripts.sim_robot_node:main",  # the old name of sim_robot, kept as an alias
            "recorder = rlgp_bringup_scripts.recorder:main",
        ],
    },
)
