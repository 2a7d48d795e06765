"""Robot files imported by name on the command line (``--robot-file arm.urdf``), recorded so that
a run can import them again without being told: :class:`RobotFile` (the file's absolute path and
the SHA-256 of its content).

:func:`import_robot_file` reads the file once, digests those bytes and parses the same bytes
(:func:`pendular_envs.model_files.read`), so that what is recorded is what was imported; the
robot (:func:`pendular_envs.robot_from_urdf` / ``robot_from_mjcf`` with their defaults, named
after the file's stem) carries the record as :attr:`~pendular_envs.robot.Robot.source`, and
its system's description (``System.to_dict``, a co-design run's ``config.json``) writes it as
``"robot_file"``.  Importing again from a record (``pendular codesign --resume``, a sweep's
driver and workers) checks the digest first: a file changed since is refused in one line
naming the file and both digests, before anything is parsed or written.  A file on disk is
untrusted input (:mod:`pendular_envs.model_files` parses it without DTDs or entities); the
digest makes sure that a resumed run continues on the robot it started with.

Python robot files (``--robot-file arm.py``) run code and are not recorded: give them again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .model_files import ModelFileError, parse_mjcf, parse_urdf, read_bytes

#: the model files this module imports, by suffix: URDF and MJCF (MuJoCo XML)
PARSERS = {".urdf": parse_urdf, ".xml": parse_mjcf}


@dataclass(frozen=True)
class RobotFile:
    """Where an imported robot came from: a model file and the SHA-256 of its content."""

    path: str
    """The file's absolute path."""
    sha256: str
    """Hex SHA-256 of the file's bytes as they were imported."""

    def to_dict(self) -> dict[str, str]:
        return {"path": self.path, "sha256": self.sha256}

    @classmethod
    def from_dict(cls, values: Any, where: str) -> RobotFile:
        """A record read back from ``where`` (a file's name, for the error)."""
        ok = isinstance(values, dict) and set(values) == {"path", "sha256"}
        if ok and isinstance(values["path"], str) and isinstance(values["sha256"], str):
            path, digest = values["path"], values["sha256"]
            if Path(path).is_absolute() and re.fullmatch(r"[0-9a-f]{64}", digest):
                return cls(path, digest)
        raise ValueError(
            f"{where}: robot_file must be {{'path': an absolute path, 'sha256': 64 hex digits}}, got {values!r}"
        )


def robot_name(path: str | Path) -> str:
    """The name a model file's robot is imported under: the file's stem, non-word characters as ``_``."""
    return re.sub(r"\W", "_", Path(path).stem)


def read_robot_file(path: str | Path, expected: str | None = None) -> tuple[bytes, RobotFile]:
    """The content of the model file ``path`` and its record; ``expected``: the recorded SHA-256,
    a :class:`ModelFileError` if the content's differs."""
    p = Path(path).absolute()
    if p.suffix.lower() not in PARSERS:
        raise ModelFileError(f"robot file {str(p)!r} must be a .urdf or MJCF .xml file")
    data = read_bytes(p)
    record = RobotFile(str(p), hashlib.sha256(data).hexdigest())
    check_digest(record, expected)
    return data, record


def check_digest(record: RobotFile, expected: str | None) -> None:
    """:class:`ModelFileError` if ``record``'s digest is not ``expected`` (None: nothing to check)."""
    if expected is not None and record.sha256 != expected:
        raise ModelFileError(
            f"robot file {record.path!r} changed since it was recorded: its SHA-256 is {record.sha256}, "
            f"the record's {expected}; restore the file, or start a new run"
        )


def import_robot_file(path: str | Path, expected: str | None = None, data: bytes | None = None) -> str:
    """Import and register the robot of the model file ``path`` (the defaults of
    :func:`pendular_envs.robot_from_urdf`, named :func:`robot_name`), carrying its
    :class:`RobotFile`; returns its env id.

    ``expected``: the recorded SHA-256, checked before the file is parsed.  ``data``: the
    file's content as read and checked elsewhere (a sweep's driver hands it to its workers);
    its digest is checked the same way.  A robot of that name registered already is kept if it
    came from the same content, else refused (naming both digests)."""
    import pendular_envs
    from pendular_envs.importers import robot_from_model

    if data is None:
        data, record = read_robot_file(path, expected)
    else:
        record = RobotFile(str(Path(path).absolute()), hashlib.sha256(data).hexdigest())
        check_digest(record, expected)
    name = robot_name(record.path)
    registered = pendular_envs.ROBOTS.get(name)
    if registered is not None:
        source = registered.source
        if source is None or source.sha256 != record.sha256:
            raise ModelFileError(
                f"robot file {record.path!r} (SHA-256 {record.sha256}): a robot named {name!r} is registered "
                f"already from {'code' if source is None else f'{source.path!r} (SHA-256 {source.sha256})'}"
            )
        return registered.env_id
    model = PARSERS[Path(record.path).suffix.lower()](record.path, data)
    robot = robot_from_model(model, name=name)
    return pendular_envs.register_robot(dataclasses.replace(robot, source=record))


def robot_file_of(env: str) -> RobotFile | None:
    """The record of the robot behind ``env`` (a short name or env id), None for one not imported
    by :func:`import_robot_file` (or not a registered pendular robot)."""
    import pendular_envs

    try:
        return pendular_envs.robot_of(env).source
    except ValueError:
        return None


def import_recorded(system: Any, where: str) -> str | None:
    """Import the robot file that a system's description (``System.to_dict``, e.g. a co-design
    run's ``config.json["system"]``, read from ``where``) records, its digest checked first;
    returns its env id, None where the description records no file."""
    record = system.get("robot_file") if isinstance(system, dict) else None
    if record is None:
        return None
    recorded = RobotFile.from_dict(record, where)
    return import_robot_file(recorded.path, expected=recorded.sha256)


def records_for(envs: Iterable[Any]) -> list[dict[str, str]]:
    """The records (:meth:`RobotFile.to_dict`, each file once) of the imported robots behind ``envs``
    (short names or env ids; anything else is skipped)."""
    records: dict[str, dict[str, str]] = {}
    for env in envs:
        record = robot_file_of(env) if isinstance(env, str) else None
        if record is not None:
            records[record.path] = record.to_dict()
    return list(records.values())


def import_records(records: Any, where: str) -> list[tuple[str, str, bytes]]:
    """Import every robot file of ``records`` (a list of :meth:`RobotFile.to_dict`, read from
    ``where``), each digest checked before anything is parsed; returns ``(path, sha256,
    content)`` per file, what :func:`import_contents` imports in another process (a sweep's
    workers) without reading the file again."""
    if not isinstance(records, list):
        raise ValueError(f"{where}: robot_files must be a list of {{'path', 'sha256'}} records, got {records!r}")
    recorded = [RobotFile.from_dict(r, where) for r in records]
    contents = []
    for r in recorded:
        data, _ = read_robot_file(r.path, r.sha256)
        import_robot_file(r.path, r.sha256, data)
        contents.append((r.path, r.sha256, data))
    return contents


def import_contents(contents: Sequence[tuple[str, str, bytes]]) -> None:
    """Import the robot files that :func:`import_records` read (digests checked again)."""
    for path, digest, data in contents:
        import_robot_file(path, digest, data)
