"""The replay buffer of the off-policy trainer, and its copy in the run folder.

With
``algo.save_buffer=true`` (the default) the replay buffer is saved beside it, in
``<run folder>/replay_buffer/`` (:func:`save_replay_buffer`: a memory-mapped copy of the storage,
TensorDict's memmap format, and ``buffer.json`` with the writer's cursor and written count), and
a resume loads it and goes on updating at once, as if never stopped. The copy is incremental:
each save writes only the transitions written since the last one (a checkpoint of a 1M buffer
every 50k frames writes 50k rows, not 1M), then ``buffer.json`` atomically; the first save (or
one after the buffer's size or entries changed) writes a whole copy into a temporary folder and
swaps it in. The copy on disk changes only in a save, so a failed (non-finite) update or a kill
between saves leaves it as the last save wrote it; a resume takes the checkpoint's written
count (a kill between the buffer's save and ``checkpoint.pt``'s leaves the buffer ahead: the
rows past the checkpoint are ignored, or, once the ring buffer has wrapped, stand in for the
older rows they overwrote). ``buffer.json`` also holds the manifest: each stored file's size
and block checksums (``zlib.crc32``; a save checksums only the blocks it wrote). A resume checks
the copy before training starts (:func:`verify_replay_buffer`): a missing folder, a missing,
extra, truncated or changed file, or an unreadable ``buffer.json`` or storage ``meta.json``
refuses the resume in one line naming the file (:class:`~pg_modules.app.trainers.errors.ResumeError`),
or, with ``algo.buffer_on_resume=refill``, goes on with an empty buffer after a one-line
warning. With ``algo.save_buffer=false`` (or ``refill``) a resume starts from an empty buffer:
it collects ``algo.learning_starts`` transitions with the current policy and noise (the uniform
random start is not repeated) before updating again.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import zlib
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer

from pg_modules.utils import atomic_write_text, fsync_path

__all__ = [
    "BUFFER_DIR",
    "ReplayBufferError",
    "make_replay_buffer",
    "save_replay_buffer",
    "verify_replay_buffer",
    "load_replay_buffer",
]

#: the replay buffer's folder in a run folder (``algo.save_buffer``)
BUFFER_DIR = "replay_buffer"

log = logging.getLogger(__name__)


def make_replay_buffer(algo, device) -> ReplayBuffer:
    """``algo.buffer_size`` transitions, uniform sampling of ``algo.batch_size``: in memory
    (``LazyTensorStorage``) or memory-mapped on disk (``LazyMemmapStorage`` in ``algo.buffer_dir``,
    a temporary folder when ``null``) per ``algo.buffer_storage``. TorchRL's plain
    :class:`~torchrl.data.ReplayBuffer` over TensorDicts: uniform sampling needs none of
    :class:`~torchrl.data.TensorDictReplayBuffer`'s priority keys (docs/design.md)."""
    if algo.buffer_storage == "disk":
        storage = LazyMemmapStorage(algo.buffer_size, scratch_dir=algo.buffer_dir, device=device)
    else:
        storage = LazyTensorStorage(algo.buffer_size, device=device)
    return ReplayBuffer(storage=storage, batch_size=algo.batch_size)


def previous_copy(folder: Path) -> Path:
    """Where a whole copy being swapped in keeps the copy it replaces (``.<name>-old``)."""
    return folder.with_name(f".{folder.name}-old")


#: the saved buffer's counters and manifest, beside its memory-mapped storage
BUFFER_META = "buffer.json"
#: ``buffer.json``'s format: 2 adds the manifest (each stored file's size and block checksums); 1 has none
BUFFER_FORMAT = 2
#: bytes per checksum in the manifest: an incremental save reads back only the blocks it wrote
CHECKSUM_BLOCK = 1 << 20


class ReplayBufferError(ValueError):
    """A saved replay buffer that would not load as it was saved. The message is one line that
    starts with the file, from the buffer folder's parent (``replay_buffer/storage/...``), and says
    what is wrong; ``fix``: what the user can do about it (``"restore it"``, ``"remove it"``)."""

    def __init__(self, message: str, fix: str = "restore it"):
        super().__init__(message)
        self.fix = fix


def _counters(buffer) -> dict:
    writer = buffer._writer
    return {
        "format": BUFFER_FORMAT,
        "capacity": buffer._storage.max_size,
        "write_count": int(writer._write_count),
        "cursor": int(writer._cursor),
        "len": len(buffer),
    }


def _write_meta(folder: Path, meta: dict) -> None:
    atomic_write_text(folder / BUFFER_META, json.dumps(meta) + "\n")


def _read_meta(folder: Path) -> dict | None:
    try:
        meta = json.loads((folder / BUFFER_META).read_bytes())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def _stored_files(folder: Path) -> list[str]:
    """The files under ``folder/storage``, as paths from ``folder``."""
    storage = folder / "storage"
    if not storage.is_dir():
        return []
    return sorted(path.relative_to(folder).as_posix() for path in storage.rglob("*") if path.is_file())


def _crc32s(path: Path, block: int = CHECKSUM_BLOCK, old: list[int] | None = None, ranges=()) -> list[int]:
    """``zlib.crc32`` of each ``block``-byte block of ``path``; with ``old`` (as many), only the
    blocks that overlap the ``[start, stop)`` byte ``ranges`` are read again."""
    blocks = -(-path.stat().st_size // block)
    if old is not None and len(old) == blocks:
        sums = list(old)
        todo = sorted({b for start, stop in ranges if stop > start for b in range(start // block, (stop - 1) // block + 1)})
    else:
        sums, todo = [0] * blocks, list(range(blocks))
    with open(path, "rb") as file:
        for b in todo:
            file.seek(b * block)
            sums[b] = zlib.crc32(file.read(block))
    return sums


def _manifest(folder: Path) -> dict:
    return {rel: {"bytes": (folder / rel).stat().st_size, "crc32": _crc32s(folder / rel)} for rel in _stored_files(folder)}


def _slot_ranges(first: int, count: int, capacity: int) -> list[list[int]]:
    """Slots ``first, first + 1, ...`` (``count`` of them, round the ring) as ``[start, stop)`` ranges."""
    if count >= capacity:
        return [[0, capacity]]
    stop = first + count
    return [[first, stop]] if stop <= capacity else [[first, capacity], [0, stop - capacity]]


def _byte_ranges(slots, file_bytes: int, capacity: int) -> list[tuple[int, int]]:
    row = file_bytes // capacity  # a memmap holds the capacity's rows, one after the other
    return [(start * row, stop * row) for start, stop in slots]


def _fsync_files(folder: Path) -> None:
    for path in sorted(folder.rglob("*"), reverse=True):  # files before their folders
        fsync_path(path)


def _incremental_copy(folder: Path, saved: dict | None, meta: dict, live, since: int | None) -> TensorDictBase | None:
    """The copy in ``folder`` (memory-mapped), where a save may write only the rows since ``since``
    into it: the same format, capacity and entries, its files as its manifest lists them and no
    save left half-done; else ``None`` (a whole copy is due)."""
    if since is None or live is None or saved is None or not since <= meta["write_count"]:
        return None
    files = saved.get("files")
    if (
        saved.get("format") != BUFFER_FORMAT
        or saved.get("capacity") != meta["capacity"]
        or saved.get("block") != CHECKSUM_BLOCK
        or "writing" in saved
        or not isinstance(files, dict)
        or sorted(files) != _stored_files(folder)
        or any((folder / rel).stat().st_size != entry["bytes"] for rel, entry in files.items())
    ):
        return None
    try:
        copy = TensorDict.load_memmap(folder / "storage")
    except Exception:  # an unreadable copy is replaced by a whole one
        return None
    return copy if set(copy.keys(True, True)) == set(live.keys(True, True)) else None


def save_replay_buffer(buffer: ReplayBuffer, folder: str | Path, since: int | None = None) -> Path:
    """Save ``buffer`` (a round-robin :class:`~torchrl.data.ReplayBuffer` of TensorDicts) into
    ``folder``: ``storage/`` (TensorDict memmaps of the whole capacity) and ``buffer.json``
    (capacity, written count, cursor, length, and the manifest: each stored file's size and the
    ``zlib.crc32`` of each of its :data:`CHECKSUM_BLOCK`-byte blocks, which
    :func:`verify_replay_buffer` checks).

    ``since``: the ``write_count`` up to which the copy in ``folder`` already holds the buffer's
    rows: only the rows written after it go to disk (in place; ``buffer.json`` first records the
    slots being written, so that a kill in the middle leaves a copy whose other blocks still
    check), are fsynced, and only their blocks' checksums are computed again; then ``buffer.json``
    is replaced atomically. ``None`` (or a copy of another capacity or entries, or one that does
    not match its manifest): a whole copy, written into a temporary folder, fsynced and swapped in
    (a crash leaves the previous copy, as ``.<name>-old`` at worst, which a resume also reads).

    Example:
        >>> import tempfile
        >>> from torchrl.data import LazyTensorStorage
        >>> buffer = ReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = buffer.extend(TensorDict({"x": torch.arange(5.0)}, [5]))
        >>> folder = save_replay_buffer(buffer, Path(tempfile.mkdtemp()) / "rb")
        >>> _ = buffer.extend(TensorDict({"x": torch.arange(5.0, 9.0)}, [4]))
        >>> _ = save_replay_buffer(buffer, folder, since=5)  # rows 5, 6, 7 and 0 only
        >>> copy = ReplayBuffer(storage=LazyTensorStorage(8))
        >>> load_replay_buffer(copy, folder), copy.write_count, copy.storage[:8]["x"].tolist()
        (True, 9, [8.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    """
    folder = Path(folder)
    meta = _counters(buffer)
    storage = buffer._storage
    live = storage._storage if storage.initialized else None
    saved = _read_meta(folder)
    copy = _incremental_copy(folder, saved, meta, live, since)
    if copy is not None:
        assert saved is not None and since is not None and live is not None  # an incremental copy: a saved one
        files = saved["files"]
        new = meta["write_count"] - since
        if new:
            capacity = meta["capacity"]
            slots = _slot_ranges(since % capacity, new, capacity)
            _write_meta(folder, {**saved, "writing": slots})
            index = torch.cat([torch.arange(start, stop) for start, stop in slots])
            copy[index] = live[index]
            _fsync_files(folder / "storage")
            files = {
                rel: entry
                if not rel.endswith(".memmap")
                else {
                    "bytes": entry["bytes"],
                    "crc32": _crc32s(folder / rel, old=entry["crc32"], ranges=_byte_ranges(slots, entry["bytes"], capacity)),
                }
                for rel, entry in files.items()
            }
        _write_meta(folder, {**meta, "block": CHECKSUM_BLOCK, "files": files})
        return folder
    tmp, old = folder.with_name(f".{folder.name}-tmp"), previous_copy(folder)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if live is not None:
        copy = live.memmap_like(tmp / "storage")
        if meta["len"]:
            copy[: meta["len"]] = live[: meta["len"]]
    _fsync_files(tmp)  # the memmaps and TensorDict's meta.json files, before the manifest that vouches for them
    _write_meta(tmp, {**meta, "block": CHECKSUM_BLOCK, "files": _manifest(tmp)})
    if folder.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(folder, old)
    os.replace(tmp, folder)
    fsync_path(folder.parent)
    shutil.rmtree(old, ignore_errors=True)
    return folder


def _json(path: Path, label: str) -> dict:
    """``path``'s JSON object, else :class:`ReplayBufferError` naming ``label``."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ReplayBufferError(f"{label} is missing") from None
    except OSError as error:
        raise ReplayBufferError(f"{label} cannot be read ({error.strerror})") from None
    try:
        value = json.loads(data)
    except ValueError:
        raise ReplayBufferError(f"{label} is not valid JSON") from None
    if not isinstance(value, dict):
        raise ReplayBufferError(f"{label} is not a JSON object")
    return value


def _size_error(label: str, size: int, expected: int, what: str) -> ReplayBufferError:
    if size < expected:
        return ReplayBufferError(f"{label} is truncated: {size} of the {expected} bytes {what}")
    return ReplayBufferError(f"{label} is {size} bytes, {size - expected} more than the {expected} {what}")


def _check_counters(meta: dict, label: str, write_count: int | None) -> None:
    for key in ("format", "capacity", "write_count", "cursor", "len"):
        value = meta.get(key)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ReplayBufferError(f"{label} is not a saved replay buffer's record ({key}: {value!r})")
    if meta["format"] not in (1, BUFFER_FORMAT):
        raise ReplayBufferError(f"{label} has format {meta['format']}, which this version of pg_modules does not read")
    capacity, count = meta["capacity"], meta["write_count"]
    if not capacity or meta["len"] != min(count, capacity) or meta["cursor"] != count % capacity:
        raise ReplayBufferError(
            f"{label} does not add up: capacity {capacity}, {count} written, cursor {meta['cursor']}, length {meta['len']}"
        )
    if write_count is not None and write_count > count:
        raise ReplayBufferError(
            f"{label} records {count} transitions written, the checkpoint {write_count}: the copy is older than the checkpoint",
            fix="restore the copy saved with this checkpoint",
        )


def _check_manifest(folder: Path, meta: dict) -> None:
    """Every file the manifest lists, at its size and block checksums (but the blocks of slots a
    killed save was writing), and no other file in ``storage/``."""
    name, files, block, writing = folder.name, meta.get("files"), meta.get("block"), meta.get("writing", [])
    try:
        assert isinstance(files, dict) and isinstance(block, int) and block > 0 and isinstance(writing, list)
        for entry in files.values():
            assert isinstance(entry["bytes"], int) and isinstance(entry["crc32"], list)
        slots = [(int(start), int(stop)) for start, stop in writing]
    except (AssertionError, KeyError, TypeError, ValueError):
        raise ReplayBufferError(f"{name}/{BUFFER_META} is not a saved replay buffer's record (its manifest)") from None
    on_disk = _stored_files(folder)
    for rel in sorted(files):
        path, label, entry = folder / rel, f"{name}/{rel}", files[rel]
        if rel not in on_disk:
            raise ReplayBufferError(f"{label} is missing")
        if rel.endswith(".json"):
            _json(path, label)
        size = path.stat().st_size
        if size != entry["bytes"]:
            raise _size_error(label, size, entry["bytes"], "the save wrote")
        unchecked: set[int] = set()
        if slots and rel.endswith(".memmap"):
            for start, stop in _byte_ranges(slots, size, meta["capacity"]):
                unchecked.update(range(start // block, (stop - 1) // block + 1) if stop > start else ())
        sums = _crc32s(path, block)
        if len(sums) != len(entry["crc32"]):
            raise ReplayBufferError(f"{name}/{BUFFER_META} is not a saved replay buffer's record (the checksums of {rel})")
        for b, (got, want) in enumerate(zip(sums, entry["crc32"], strict=True)):
            if b not in unchecked and got != want:
                raise ReplayBufferError(
                    f"{label} has changed since the save: bytes {b * block}-{min((b + 1) * block, size) - 1} do not match their checksum"
                )
    extra = sorted(set(on_disk) - set(files))
    if extra:
        raise ReplayBufferError(f"{name}/{extra[0]} is not a file of the saved buffer", fix="remove it")


def _check_layout(storage: Path, label: str, rows: int | None) -> None:
    """Each tensor that ``storage/meta.json`` (TensorDict's memmap format) describes has its
    ``.memmap`` file, of the size its shape and dtype take (and ``rows`` rows); no other
    ``.memmap`` file beside them. Sub-TensorDicts: the same in their folders."""
    if not storage.is_dir():
        raise ReplayBufferError(f"{label}/ is missing")
    meta = _json(storage / "meta.json", f"{label}/meta.json")
    expected = set()
    for key, value in meta.items():
        if not isinstance(value, dict):
            continue
        if "dtype" in value and "shape" in value:  # a tensor: <key>.memmap
            expected.add(f"{key}.memmap")
            dtype = getattr(torch, str(value["dtype"]).removeprefix("torch."), None)
            shape = value["shape"]
            if not isinstance(dtype, torch.dtype) or not isinstance(shape, list) or not all(isinstance(n, int) for n in shape):
                raise ReplayBufferError(
                    f"{label}/meta.json does not describe {key!r} (dtype {value['dtype']!r}, shape {shape!r})"
                )
            if value.get("is_nested"):
                continue
            if rows is not None and (not shape or shape[0] != rows):
                raise ReplayBufferError(f"{label}/meta.json gives {key!r} the shape {shape}, not the buffer's capacity {rows}")
            path = storage / f"{key}.memmap"
            if not path.is_file():
                raise ReplayBufferError(f"{label}/{key}.memmap is missing")
            size, need = path.stat().st_size, math.prod(shape) * dtype.itemsize
            if size != need:
                raise _size_error(f"{label}/{key}.memmap", size, need, f"its {shape} {value['dtype']} tensor takes")
        elif "type" in value:  # a sub-TensorDict, in its own folder
            _check_layout(storage / key, f"{label}/{key}", rows)
    extra = sorted(path.name for path in storage.glob("*.memmap") if path.name not in expected)
    if extra:
        raise ReplayBufferError(f"{label}/{extra[0]} is not a tensor of {label}/meta.json", fix="remove it")


def verify_replay_buffer(folder: str | Path, write_count: int | None = None) -> dict:
    """Check a saved replay buffer before :func:`load_replay_buffer` reads it; raise
    :class:`ReplayBufferError` naming the first file that is wrong.

    A :func:`save_replay_buffer` copy: ``buffer.json`` parses and adds up, and records at least
    ``write_count`` transitions (the checkpoint's); every file its manifest lists is there, at its
    saved size and checksums, and no other file is in ``storage/``. Every copy (also one saved
    before the manifest, or TorchRL's ``dumps``, where no checksum can be checked): each tensor's
    ``.memmap`` has the size its shape and dtype take. Returns ``buffer.json``'s record (``{}``
    for TorchRL's ``dumps``).

    Example:
        >>> import tempfile
        >>> from torchrl.data import LazyTensorStorage
        >>> buffer = ReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = buffer.extend(TensorDict({"x": torch.arange(5.0)}, [5]))
        >>> folder = save_replay_buffer(buffer, Path(tempfile.mkdtemp()) / "rb")
        >>> verify_replay_buffer(folder)["write_count"]
        5
        >>> with open(folder / "storage" / "x.memmap", "r+b") as file:
        ...     _ = file.truncate(12)
        >>> try:
        ...     verify_replay_buffer(folder)
        ... except ReplayBufferError as error:
        ...     print(error)
        rb/storage/x.memmap is truncated: 12 of the 32 bytes the save wrote
    """
    folder = Path(folder)
    name = folder.name
    if not (folder / BUFFER_META).exists() and (folder / "storage").is_dir() and (folder / "writer").is_dir():
        # TorchRL's dumps (storage/, writer/, sampler/): no manifest, the sizes are checked
        for path in sorted(folder.rglob("*.json")):
            _json(path, f"{name}/{path.relative_to(folder).as_posix()}")
        _check_layout(folder / "storage", f"{name}/storage", None)
        return {}
    label = f"{name}/{BUFFER_META}"
    meta = _json(folder / BUFFER_META, label)
    _check_counters(meta, label, write_count)
    if meta["format"] >= 2:
        _check_manifest(folder, meta)
    if meta["len"] or (folder / "storage").exists():
        _check_layout(folder / "storage", f"{name}/storage", meta["capacity"])
    return meta


def load_replay_buffer(buffer: ReplayBuffer, folder: str | Path, write_count: int | None = None) -> bool:
    """Fill the empty ``buffer`` from a :func:`save_replay_buffer` copy in ``folder`` (or one of
    TorchRL's ``ReplayBuffer.dumps``, the format of earlier checkpoints), checked first by
    :func:`verify_replay_buffer` (:class:`ReplayBufferError`: nothing loaded). ``write_count``: the
    checkpoint's, where the copy went on past it (a kill between the two saves). Returns whether
    the buffer now holds the copy slot for slot (the same capacity: later saves can be
    incremental); a buffer of another capacity gets the newest rows, oldest first. Slots that a
    killed save was writing (their transitions may be half old, half new) are left out."""
    folder = Path(folder)
    meta = verify_replay_buffer(folder, write_count)
    try:
        if not meta:  # TorchRL's dumps (storage/, writer/, sampler/)
            buffer.loads(str(folder))
            return False
        count = meta["write_count"] if write_count is None else min(write_count, meta["write_count"])
        capacity = meta["capacity"]
        rows = min(count, capacity)
        if not rows:
            return buffer._storage.max_size == capacity
        copy = TensorDict.load_memmap(folder / "storage")
        cursor = count % capacity
        order = torch.arange(rows) if count <= capacity else (torch.arange(capacity) + cursor) % capacity
        torn = torch.cat([torch.arange(start, stop) for start, stop in meta.get("writing", [])] or [torch.arange(0)])
        kept = order[~torch.isin(order, torn)]
        if buffer._storage.max_size == capacity and len(kept) == rows:
            buffer.extend(copy[:rows].clone())  # slot i of the copy into slot i
            buffer._writer._cursor = cursor
            buffer._writer._write_count = count
            return True
        buffer.extend(copy[kept].clone())
        return False
    except Exception as error:  # past verify_replay_buffer's checks, TensorDict's or TorchRL's own reading
        buffer.empty()
        lines = str(error).strip().splitlines() or [type(error).__name__]
        raise ReplayBufferError(f"{folder.name}/storage cannot be loaded: {lines[0]}") from error
