"""Reading the files a user or a remote client names (worlds, robot configs, URDFs, tasks, parameter files).

Every file-taking interface reads through here, so each gets the same guarantees: only regular files are read, and
opening never blocks (a FIFO or a device is refused, not waited on); a size limit bounds the work; bytes that are not
UTF-8 text and YAML that is malformed, nested without end or uses aliases (a few KB of `&a [*a, *a, ...]` expand to
gigabytes) become ConfigErrors. Messages name the file and the problem in bounded length, never the file's content:
a service that echoed content would let any client read any file the node can.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any, Iterable

import yaml

from .errors import ConfigError

MAX_TEXT_BYTES = 1 << 20  # a world, robot config, task or parameter file: the largest packaged one is 7 KB
MAX_URDF_BYTES = 16 << 20  # URDFs with inline meshes run to a few MB
MAX_MESSAGE_CHARS = 500  # an error message, so a reply or a log line stays readable
MAX_PATH_CHARS = 200  # of a path quoted in a message


def bounded(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """text, cut to at most limit characters (marked with how much was left out)."""
    if len(text) <= limit:
        return text
    return f"{text[: limit - 40]}... ({len(text) - limit + 40} more characters)"


def shown_path(path: str | os.PathLike[str]) -> str:
    """The path as a message shows it: a client can send a path of megabytes."""
    return bounded(os.fspath(path), MAX_PATH_CHARS)


_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def read_text(path: str | os.PathLike[str], what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The UTF-8 text of the regular file at path; ConfigError('<what> <path>: <problem>') otherwise."""
    name = f"{what} {shown_path(path)}"
    try:
        # O_NONBLOCK: opening a FIFO without a writer returns at once instead of waiting; fstat then refuses it
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise ConfigError(f"{name}: cannot read: file not found") from None
    except OSError as error:
        raise ConfigError(f"{name}: cannot read ({error.strerror})") from None
    except ValueError:  # a NUL character in the path
        raise ConfigError(f"{name}: not a valid path (it contains a NUL character)") from None
    try:
        status = os.fstat(descriptor)
        if not stat.S_ISREG(status.st_mode):
            kind = next((label for test, label in _KINDS if test(status.st_mode)), "not a regular file")
            raise ConfigError(f"{name}: is {kind}; only regular files are read")
        if status.st_size > max_bytes:
            raise ConfigError(f"{name}: is {status.st_size} bytes; the limit is {max_bytes} bytes")
        chunks, remaining = [], max_bytes + 1  # +1: a file that grew past the limit since fstat is caught too
        while remaining > 0:
            chunk = os.read(descriptor, min(remaining, 1 << 16))
            if not chunk:
                break
            chunks.append(chunk)
            remaining -= len(chunk)
    except OSError as error:
        raise ConfigError(f"{name}: cannot read ({error.strerror})") from None
    finally:
        os.close(descriptor)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise ConfigError(f"{name}: is more than {max_bytes} bytes; the limit is {max_bytes} bytes")
    if b"\x00" in data:
        raise ConfigError(f"{name}: contains NUL bytes (a binary file?); expected UTF-8 text")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(
            f"{name}: not UTF-8 text (invalid byte at offset {error.start}); expected UTF-8 text"
        ) from None


class NoAliasLoader(yaml.SafeLoader):
    """SafeLoader refusing aliases (*name): nothing in R-LGP's files needs them, and they let a small file expand
    without bound."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            raise yaml.composer.ComposerError(
                None, None, "YAML aliases (*name) are not accepted", self.peek_event().start_mark
            )
        return super().compose_node(parent, index)


def parse_yaml(text: str, source: str, loader: type[NoAliasLoader] = NoAliasLoader) -> Any:
    """The YAML document in text (read from source); ConfigError with the line, column and problem otherwise."""
    try:
        return yaml.load(text, Loader=loader)
    except yaml.MarkedYAMLError as error:
        where = (
            f"line {error.problem_mark.line + 1}, column {error.problem_mark.column + 1}: "
            if error.problem_mark is not None
            else ""
        )
        # the problem only: the error's own text quotes the offending lines of the file
        raise ConfigError(
            bounded(f"{shown_path(source)}: not valid YAML: {where}{error.problem or error.context}")
        ) from None
    except yaml.YAMLError as error:
        raise ConfigError(bounded(f"{shown_path(source)}: not valid YAML ({type(error).__name__})")) from None
    except RecursionError:
        raise ConfigError(f"{shown_path(source)}: not valid YAML: nested too deeply") from None


def read_yaml(path: str | os.PathLike[str], what: str, loader: type[NoAliasLoader] = NoAliasLoader) -> Any:
    """read_text and parse_yaml in one, messages naming `what` and the file."""
    return parse_yaml(read_text(path, what), f"{what} {os.fspath(path)}", loader)


def inside_directories(path: str | os.PathLike[str], directories: Iterable[str | os.PathLike[str]], what: str) -> Path:
    """path resolved (symlinks followed), if it lies in one of directories; ConfigError naming them otherwise."""
    try:
        resolved = Path(os.path.realpath(path))
    except (OSError, ValueError):
        raise ConfigError(f"{what} {shown_path(path)}: not a valid path") from None
    allowed = [Path(os.path.realpath(directory)) for directory in directories]
    if not any(resolved.is_relative_to(directory) for directory in allowed):
        raise ConfigError(
            bounded(f"{what} {shown_path(path)}: outside the allowed directories {[str(d) for d in allowed]}")
        )
    return resolved
