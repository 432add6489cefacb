"""The repository is a colcon workspace of seven ROS packages that builds and installs where ROS tools
look, declares dependencies this environment really provides, and sets itself up idempotently."""

import ast
import configparser
import filecmp
import importlib.metadata
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import PackageNotFoundError, get_package_prefix
from catkin_pkg.package import parse_package

REPO = Path(__file__).resolve().parents[1]
WORKSPACE = REPO / "ros_ws"
INSTALL = WORKSPACE / "install"
SCRIPTS = REPO / "rlgp_bringup_scripts" / "scripts"
# The ament_python packages: the shared ones in ros_ws/src, the rest at the repository root.
SHARED_PYTHON_PACKAGES = ("rlgp_core", "rlgp_ros_common")
PYTHON_PACKAGES = (*SHARED_PYTHON_PACKAGES, "rlgp_reachability_srv", "rlgp_planner", "rlgp_bringup_scripts")
DATA_PACKAGES = ("rlgp_interfaces", "rlgp_description")  # ament_cmake
PACKAGE_DIRS = {
    **{name: WORKSPACE / "src" / name for name in (*SHARED_PYTHON_PACKAGES, *DATA_PACKAGES)},
    **{name: REPO / name for name in PYTHON_PACKAGES if name not in SHARED_PYTHON_PACKAGES},
}
SETUP_HINT = "run `bash rlgp_bringup_scripts/scripts/setup_env.sh` (or the tests through run_tests.sh)"

# rosdep keys that are not ROS packages in this venv's ament index, and the module each one provides.
# (On the robot pinocchio is a ROS package; here it comes from the `pin` wheel.)
NON_AMENT_KEY_MODULES = {
    "python3-numpy": "numpy",
    "python3-scipy": "scipy",
    "python3-yaml": "yaml",
    "python3-matplotlib": "matplotlib",
    "python3-pil": "PIL",
    "python3-imageio": "imageio",
    "python3-pytest": "pytest",
    "python3-pybullet-pip": "pybullet",
    "casadi-pip": "casadi",
    "pinocchio": "pinocchio",
}
# what only `ros2 launch` on a full ROS 2 install needs (launch/rlgp.launch.py); not on PyPI, so not in this venv
FULL_INSTALL_KEYS = {"launch_ros"}


def console_scripts(package: str) -> dict[str, str]:
    """name -> 'module:function' of setup.py's console_scripts, read from its source, not from a build."""
    tree = ast.parse((PACKAGE_DIRS[package] / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    entries = [ast.literal_eval(element) for element in value.elts]
                    return dict(tuple(part.strip() for part in entry.split("=")) for entry in entries)
    raise AssertionError(f"{package}/setup.py declares no console_scripts")


def installed(*parts: str) -> Path:
    if not INSTALL.is_dir():
        pytest.fail(f"{INSTALL} does not exist; {SETUP_HINT}")
    return INSTALL.joinpath(*parts)


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_python_package_has_ament_python_layout(package: str) -> None:
    root = PACKAGE_DIRS[package]
    manifest = parse_package(str(root / "package.xml"))  # catkin_pkg validates names and maintainer emails
    assert manifest.package_format == 3
    assert manifest.name == package
    assert manifest.get_build_type() == "ament_python"
    assert manifest.licenses == ["Apache-2.0"]
    assert (root / "setup.py").is_file()
    assert (root / "resource" / package).is_file()
    assert (root / package / "__init__.py").is_file()
    setup_cfg = configparser.ConfigParser()
    setup_cfg.read(root / "setup.cfg")
    assert setup_cfg["develop"]["script_dir"] == f"$base/lib/{package}"
    assert setup_cfg["install"]["install_scripts"] == f"$base/lib/{package}"


def test_interface_package_is_an_ament_cmake_interface_package() -> None:
    manifest = parse_package(str(PACKAGE_DIRS["rlgp_interfaces"] / "package.xml"))
    assert manifest.package_format == 3
    assert manifest.get_build_type() == "ament_cmake"
    assert [group.name for group in manifest.member_of_groups] == ["rosidl_interface_packages"]


def test_repository_root_is_not_a_package() -> None:
    # colcon stops crawling at a package, so a root package would hide the real ones.
    assert not (REPO / "setup.py").exists()
    assert not (REPO / "package.xml").exists()


def test_colcon_finds_exactly_the_seven_packages_from_ros_ws() -> None:
    colcon = Path(sys.executable).with_name("colcon")
    listing = subprocess.run(
        [str(colcon), "list"], cwd=WORKSPACE, capture_output=True, text=True, timeout=120, check=True
    ).stdout
    found = {}
    for line in listing.splitlines():
        name, path, _ = line.split("\t")
        found[name] = (WORKSPACE / path).resolve()
    assert found == {name: path.resolve() for name, path in PACKAGE_DIRS.items()}


@pytest.mark.parametrize("package", sorted(PACKAGE_DIRS))
def test_every_declared_dependency_is_provided_here(package: str) -> None:
    manifest = parse_package(str(PACKAGE_DIRS[package] / "package.xml"))
    keys = {
        dependency.name
        for dependency in manifest.build_depends
        + manifest.buildtool_depends
        + manifest.exec_depends
        + manifest.test_depends
    }
    missing = []
    for key in sorted(keys - FULL_INSTALL_KEYS):
        if key in NON_AMENT_KEY_MODULES:
            if importlib.util.find_spec(NON_AMENT_KEY_MODULES[key]) is None:
                missing.append(f"{key} (module {NON_AMENT_KEY_MODULES[key]})")
            continue
        try:
            get_package_prefix(key)
        except PackageNotFoundError:
            missing.append(key)
    assert not missing, (
        f"{package}/package.xml declares {missing}, which is neither a ROS package on "
        f"AMENT_PREFIX_PATH nor a known pip/system key; {SETUP_HINT}"
    )


EXECUTABLE_PACKAGES = ("rlgp_reachability_srv", "rlgp_planner", "rlgp_bringup_scripts")


@pytest.mark.parametrize("package", EXECUTABLE_PACKAGES)
def test_console_scripts_are_installed_where_ros2_run_looks(package: str) -> None:
    scripts = console_scripts(package)
    assert scripts, f"{package} declares no executables"
    for executable, target in scripts.items():
        module = target.split(":")[0]
        assert (PACKAGE_DIRS[package] / (module.replace(".", "/") + ".py")).is_file(), (
            f"{package}: executable {executable} names module {module}, which does not exist"
        )
        path = installed(package, "lib", package, executable)
        assert path.is_file(), f"{path} missing; {SETUP_HINT}"
        assert os.access(path, os.X_OK)
        interpreter = path.read_text().splitlines()[0].removeprefix("#!")
        assert Path(interpreter).is_file(), f"{path} runs {interpreter}, which does not exist; {SETUP_HINT}"


@pytest.mark.parametrize("package", sorted(PACKAGE_DIRS))
def test_manifest_and_index_marker_are_installed(package: str) -> None:
    assert filecmp.cmp(
        installed(package, "share", package, "package.xml"), PACKAGE_DIRS[package] / "package.xml", shallow=False
    ), f"installed package.xml differs from the source; {SETUP_HINT}"
    assert installed(package, "share", "ament_index", "resource_index", "packages", package).is_file()


def test_the_description_installs_configs_and_urdfs_with_their_sub_folders() -> None:
    source_root = PACKAGE_DIRS["rlgp_description"]
    sources = [path for folder in ("config", "urdf") for path in (source_root / folder).rglob("*") if path.is_file()]
    assert sources, "rlgp_description has no config or urdf files"
    share = installed("rlgp_description", "share", "rlgp_description")
    for source in sources:
        target = share / source.relative_to(source_root)
        assert target.is_file() and filecmp.cmp(source, target, shallow=False), (
            f"{target} missing or stale; {SETUP_HINT}"
        )


def test_requirements_are_exact_pins_that_this_venv_satisfies() -> None:
    requirements = (REPO / "rlgp_bringup_scripts" / "requirements.txt").read_text().splitlines()
    pins = [line.strip() for line in requirements if line.strip() and not line.lstrip().startswith("#")]
    assert pins
    mismatched = []
    for pin in pins:
        match = re.fullmatch(r"([A-Za-z0-9_.-]+)(\[[a-z0-9_,-]+\])?==([A-Za-z0-9_.+-]+)", pin)
        assert match, f"requirements.txt line {pin!r} is not an exact pin name==version"
        name, version = match.group(1), match.group(3)
        try:
            found = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found = "not installed"
        if found != version:
            mismatched.append(f"{name}: pinned {version}, found {found}")
    assert not mismatched, f"venv differs from requirements.txt: {mismatched}; {SETUP_HINT}"


def test_second_setup_run_does_no_work() -> None:
    """What a set-up run does is what it logs: with nothing changed, it installs, creates, patches and builds
    nothing (counted by its steps, not timed: the machine is shared)."""
    environment = {**os.environ, "RLGP_VENV": sys.prefix}
    command = ["bash", str(SCRIPTS / "setup_env.sh")]
    subprocess.run(command, env=environment, capture_output=True, text=True, timeout=600, check=True)
    # In a work tree others edit, a file may change between two runs and rightly cause a rebuild; a
    # few tries tell that apart from a stamp that never matches.
    for _ in range(3):
        run = subprocess.run(command, env=environment, capture_output=True, text=True, timeout=600, check=True)
        if "ros_ws build up to date" in run.stdout:
            break
    steps = [line for line in run.stdout.splitlines() if line.startswith("[setup_env] ")]
    assert steps == [
        "[setup_env] python packages up to date",
        "[setup_env] ros_ws build up to date",
        "[setup_env] ready: source rlgp_bringup_scripts/scripts/env.sh",
    ], f"a set-up run with nothing to do did work:\n{run.stdout}"
