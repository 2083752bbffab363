"""The backup archive: a gzip-compressed tar whose last member, ``manifest.json``, lists every other
member with its size and SHA-256.

The manifest comes last because its checksums are taken while the members are written (each file
is read once, straight into the archive). Reading verifies all of it before anything is restored:
a truncated or corrupted archive, a member whose checksum differs, a member the manifest does not
list (or one it lists that is missing) and a name that would land outside the staging folder all
stop the restore with the member named.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tarfile
import zlib
from pathlib import Path, PurePosixPath
from typing import Any, BinaryIO

__all__ = ["FORMAT", "FORMAT_VERSION", "MANIFEST", "ArchiveWriter", "BackupError", "read_archive"]

FORMAT = "leaderid-backup"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
CHUNK = 1 << 20


class BackupError(ValueError):
    """A backup or restore that cannot go on; the message says what was wrong and what to do."""


class _Hashing(io.RawIOBase):
    """A file read through once, its bytes hashed on the way (what tarfile reads is what is summed)."""

    def __init__(self, handle: BinaryIO) -> None:
        self.handle = handle
        self.sha = hashlib.sha256()

    def readable(self) -> bool:
        return True

    def read(self, size: int = -1) -> bytes:
        data = self.handle.read(size)
        self.sha.update(data)
        return data


class ArchiveWriter:
    """Writes ``out`` through ``out.partial``; only ``finish`` puts the archive under its name, so
    a backup that fails leaves no archive that looks complete."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.partial = out.with_name(out.name + ".partial")
        self.members: dict[str, dict[str, Any]] = {}
        fd = os.open(self.partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        self._file = os.fdopen(fd, "wb")
        # Closed by finish() or abandon(): the writer outlives any one block.
        self._tar = tarfile.open(fileobj=self._file, mode="w:gz", compresslevel=6)  # noqa: SIM115

    def add_file(self, member: str, source: Path, **meta: Any) -> None:
        info = tarfile.TarInfo(member)
        info.size = source.stat().st_size
        info.mtime = int(source.stat().st_mtime)
        info.mode = 0o600
        with source.open("rb") as handle:
            hashing = _Hashing(handle)
            self._tar.addfile(info, hashing)
        self.members[member] = {"size": info.size, "sha256": hashing.sha.hexdigest(), **meta}

    def add_bytes(self, member: str, data: bytes, **meta: Any) -> None:
        info = tarfile.TarInfo(member)
        info.size = len(data)
        info.mode = 0o600
        self._tar.addfile(info, io.BytesIO(data))
        self.members[member] = {"size": len(data), "sha256": hashlib.sha256(data).hexdigest(), **meta}

    def finish(self, manifest: dict[str, Any]) -> Path:
        body = json.dumps({**manifest, "members": self.members}, indent=1, sort_keys=True).encode()
        info = tarfile.TarInfo(MANIFEST)
        info.size = len(body)
        info.mode = 0o600
        self._tar.addfile(info, io.BytesIO(body))
        self._tar.close()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        os.replace(self.partial, self.out)
        return self.out

    def abandon(self) -> None:
        with contextlib.suppress(Exception):  # the archive is thrown away anyway
            self._tar.close()
        self._file.close()
        self.partial.unlink(missing_ok=True)


def _safe_name(name: str) -> bool:
    parts = PurePosixPath(name).parts
    return bool(parts) and not name.startswith("/") and ".." not in parts and "\\" not in name


def _extract(tar: tarfile.TarFile, member: tarfile.TarInfo, target: Path) -> str:
    target.parent.mkdir(parents=True, exist_ok=True)
    source = tar.extractfile(member)
    assert source is not None
    sha = hashlib.sha256()
    with target.open("wb") as out:
        while chunk := source.read(CHUNK):
            sha.update(chunk)
            out.write(chunk)
    return sha.hexdigest()


def read_archive(path: Path, into: Path) -> dict[str, Any]:
    """Unpack the archive at ``path`` into the empty folder ``into`` and check it whole; returns
    its manifest. Raises BackupError naming what is wrong."""
    if not path.is_file():
        raise BackupError(f"there is no backup archive at {path}; give the file `leaderid backup` "
                          f"wrote (e.g. leaderid-backup.tar.gz)")
    damaged = (f"the backup archive {path} is damaged or truncated (it could not be read to its "
               f"end); take the archive again from where it was stored, or use an older backup")
    found: dict[str, str] = {}
    try:
        with tarfile.open(path, mode="r:*") as tar:
            while (member := tar.next()) is not None:
                if not (member.isfile() and _safe_name(member.name)):
                    raise BackupError(f"the archive {path} holds {member.name!r}, which is not a "
                                      f"plain file inside the archive; it was not made by "
                                      f"`leaderid backup`")
                if member.name in found:
                    raise BackupError(f"the archive {path} holds {member.name!r} twice; it was not "
                                      f"made by `leaderid backup`")
                found[member.name] = _extract(tar, member, into / member.name)
    except BackupError:
        raise
    except (tarfile.TarError, EOFError, zlib.error, OSError) as exc:
        raise BackupError(f"{damaged} ({exc})") from exc
    if MANIFEST not in found:
        raise BackupError(f"the archive {path} has no {MANIFEST}: it is truncated (the manifest "
                          f"is written last) or was not made by `leaderid backup`")
    try:
        manifest = json.loads((into / MANIFEST).read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BackupError(f"{damaged} ({MANIFEST} is not valid JSON: {exc})") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise BackupError(f"the archive {path} is not a leaderid backup ({MANIFEST} does not say "
                          f"format = {FORMAT!r})")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise BackupError(f"the archive {path} is backup format version "
                          f"{manifest.get('format_version')!r}; this leaderid reads version "
                          f"{FORMAT_VERSION}; restore it with the leaderid version that made it "
                          f"({manifest.get('leaderid_version', 'unknown')})")
    members = manifest.get("members")
    if not isinstance(members, dict):
        raise BackupError(f"the archive {path}: {MANIFEST} lists no members")
    for name, meta in members.items():
        if name not in found:
            raise BackupError(f"the archive {path} lacks {name!r}, which its manifest lists; "
                              f"{damaged}")
        if found[name] != meta.get("sha256"):
            raise BackupError(f"the archive {path}: the checksum of {name!r} does not match the "
                              f"manifest (SHA-256 {found[name][:16]}…, expected "
                              f"{str(meta.get('sha256'))[:16]}…); the archive was altered or "
                              f"damaged; nothing was restored")
    extra = sorted(set(found) - set(members) - {MANIFEST})
    if extra:
        raise BackupError(f"the archive {path} holds {', '.join(extra)}, which its manifest does "
                          f"not list; it was altered after `leaderid backup` wrote it")
    return manifest
