"""Every file-taking interface reads through input_files: regular files only, never blocking, bounded, with messages
that name the file and the problem but carry none of its content (issue 13, defects 1, 3, 4, 5, 6, 7, 14)."""

from __future__ import annotations

import os
import threading
from pathlib import Path

import pytest

from rlgp_core.errors import ConfigError
from rlgp_core.input_files import MAX_MESSAGE_CHARS, MAX_TEXT_BYTES, inside_directories, read_text
from rlgp_core.robot_model import RobotConfig
from rlgp_core.world import load_world
from rlgp_planner.pddl_model import load_domain, load_problem

REPO = Path(__file__).resolve().parents[1]
WORLD = REPO / "ros_ws/src/rlgp_description/config/worlds/pick_and_place.yaml"
DOMAIN = REPO / "ros_ws/src/rlgp_description/config/tasks/domain.pddl"
SECRET = "s3cr3t-token-4711"


def alias_bomb(levels: int = 9) -> str:
    """A ~1 KB YAML file whose aliases expand to 10^9 strings."""
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 10)}]" for k in range(1, levels)]
    return "\n".join(lines) + "\n"


def test_a_non_utf8_world_file_is_a_config_error_naming_the_encoding(tmp_path):
    """Old: UnicodeDecodeError escaped load_world and the service node exited 1 (defect 1)."""
    path = tmp_path / "latin1.yaml"
    path.write_bytes(WORLD.read_bytes().replace(b"pick_and_place", b"pick_\xe9_place"))
    with pytest.raises(ConfigError, match="not UTF-8 text") as caught:
        load_world(path)
    assert str(path) in str(caught.value)


def test_an_alias_bomb_is_refused_with_a_short_message(tmp_path):
    """Old: the aliases expanded and the error embedded the structure (1.7 KB file, 15.3 MB message; defect 3)."""
    path = tmp_path / "bomb.yaml"
    path.write_text(alias_bomb())
    with pytest.raises(ConfigError, match="aliases") as caught:
        load_world(path)
    assert len(str(caught.value)) <= MAX_MESSAGE_CHARS


def test_a_text_file_read_as_a_world_keeps_its_content_out_of_the_message(tmp_path):
    """Old: a plain-text file came back in the error ("expected a mapping, got 'root:x:0:0...'"; defect 4)."""
    path = tmp_path / "passwd"
    path.write_text(f"root:x:0:0:{SECRET}:/root:/bin/bash\n")
    with pytest.raises(ConfigError, match="expected a mapping") as caught:
        load_world(path)
    assert SECRET not in str(caught.value)


def test_a_yaml_syntax_error_names_line_and_column_but_not_the_line_itself(tmp_path):
    """Old: PyYAML's message quotes the offending lines of the file (defect 4)."""
    path = tmp_path / "broken.yaml"
    path.write_text(f"name: x\npassword: {SECRET}: [\n")
    with pytest.raises(ConfigError, match="line 2") as caught:
        load_world(path)
    assert SECRET not in str(caught.value)


def test_a_world_with_a_huge_value_gets_a_bounded_message(tmp_path):
    """Old: the message quoted the whole value (defect 3, without aliases)."""
    path = tmp_path / "huge_name.yaml"
    path.write_text(WORLD.read_text().replace("name: pick_and_place", f"name: [{', '.join(['1'] * 50000)}]", 1))
    with pytest.raises(ConfigError) as caught:
        load_world(path)
    assert len(str(caught.value)) <= MAX_MESSAGE_CHARS


def test_a_fifo_is_refused_at_once_instead_of_blocking(tmp_path):
    """Old: Path.read_text on a FIFO waited for a writer forever, one service thread per request (defect 5)."""
    fifo = tmp_path / "world.fifo"
    os.mkfifo(fifo)
    outcome: list[BaseException] = []
    reader = threading.Thread(
        target=lambda: outcome.append(pytest.raises(ConfigError, load_world, fifo).value), daemon=True
    )
    reader.start()
    reader.join(10.0)
    if reader.is_alive():
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # release the blocked reader before failing
        pytest.fail("reading a FIFO blocked")
    assert "a FIFO" in str(outcome[0]) and "regular files" in str(outcome[0])


def test_a_directory_and_a_device_are_refused_by_kind(tmp_path):
    """Old: a directory as robot_config raised IsADirectoryError (the bare reachability_service's '.', defect 14)."""
    with pytest.raises(ConfigError, match="is a directory"):
        RobotConfig.from_yaml(tmp_path)
    with pytest.raises(ConfigError, match="character device"):
        read_text("/dev/zero", "world file")


def test_a_file_over_the_size_limit_is_refused_without_parsing(tmp_path):
    """Old: any size was read and parsed (a 32 MB world took 25 s; defect 6)."""
    path = tmp_path / "big.yaml"
    path.write_text("# padding\n" * (MAX_TEXT_BYTES // 10 + 1))
    with pytest.raises(ConfigError, match=f"the limit is {MAX_TEXT_BYTES} bytes"):
        load_world(path)


def test_deep_nesting_is_a_config_error_not_a_recursion_error(tmp_path):
    """Old: PyYAML's composer recursed until RecursionError, which no caller catches."""
    path = tmp_path / "deep.yaml"
    path.write_text("[" * 100_000)
    with pytest.raises(ConfigError, match="nested too deeply|not valid YAML"):
        load_world(path)


def test_a_path_with_a_nul_character_and_a_megabyte_path_get_short_messages():
    with pytest.raises(ConfigError, match="NUL character"):
        read_text("world\0.yaml", "world file")
    with pytest.raises(ConfigError) as caught:
        read_text("/" + "x" * 1_000_000, "world file")
    assert len(str(caught.value)) <= MAX_MESSAGE_CHARS


@pytest.mark.parametrize(
    "loader", [load_domain, lambda path: load_problem(path, load_domain(DOMAIN))], ids=["domain", "problem"]
)
def test_a_binary_task_file_is_a_config_error_with_a_message(tmp_path, loader):
    """Old: UnicodeDecodeError is no OSError, so it escaped _read_file and the planner's goal aborted with an empty
    message (defect 7)."""
    path = tmp_path / "task.pddl"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError) as caught:
        loader(path)
    assert str(path) in str(caught.value) and "UTF-8" in str(caught.value)


def test_the_allow_list_follows_symlinks_out_of_its_directories(tmp_path):
    allowed, outside = tmp_path / "worlds", tmp_path / "elsewhere"
    allowed.mkdir()
    outside.mkdir()
    (outside / "w.yaml").write_text("name: w\n")
    (allowed / "link.yaml").symlink_to(outside / "w.yaml")
    (allowed / "own.yaml").write_text("name: own\n")
    assert inside_directories(allowed / "own.yaml", [allowed], "world file") == (allowed / "own.yaml").resolve()
    for escaping in (allowed / "link.yaml", allowed / ".." / "elsewhere" / "w.yaml", Path("/etc/passwd")):
        with pytest.raises(ConfigError, match="outside the allowed directories"):
            inside_directories(escaping, [allowed], "world file")
