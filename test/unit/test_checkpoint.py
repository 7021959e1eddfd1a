import os

import numpy as np
import pytest

from feast_rl_ros.core import checkpoint as ck
from test.unit.test_agent import agent_for, drive


@pytest.mark.parametrize("preset", ["cart_pole", "acrobot"])
def test_round_trip_gives_bit_identical_continuation(tmp_path, preset):
    a = agent_for(preset, batch=2)
    drive(a, 300, seed=1)
    ck.save_agent(tmp_path / "a.npz", a)
    b, _ = ck.load_agent(tmp_path / "a.npz")
    for (a1, d1, w1), (a2, d2, w2) in zip(drive(a, 300, seed=2), drive(b, 300, seed=2), strict=True):
        np.testing.assert_array_equal(a1, a2)
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_array_equal(w1, w2)


def _middle_of(path, member: str) -> int:
    """The offset in ``path`` (an uncompressed .npz) of the middle byte of ``member``'s data."""
    import struct
    import zipfile

    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    raw = path.read_bytes()
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26:info.header_offset + 30])
    return info.header_offset + 30 + name_len + extra_len + info.file_size // 2


def test_corrupted_file_is_detected_and_previous_kept(tmp_path):
    a = agent_for("cart_pole")
    path = tmp_path / "a.npz"
    ck.save_agent(path, a)
    drive(a, 50)
    ck.save_agent(path, a)  # the first file becomes a.prev.npz
    data = bytearray(path.read_bytes())
    data[_middle_of(path, "layer0.w.npy")] ^= 0xFF  # a weight's byte (a zip header's time is not checked)
    path.write_bytes(bytes(data))
    with pytest.raises(ck.CheckpointError):
        ck.load_arrays(path)
    _, _, used = ck.load_with_fallback(path)
    assert used.name == "a.prev.npz"
    path.write_bytes(bytes(data[:100]))
    with pytest.raises(ck.CheckpointError, match=r"truncated|unreadable"):
        ck.load_arrays(path)


def test_wrong_shape_is_a_clear_error_and_leaves_state_untouched(tmp_path):
    small = agent_for("cart_pole")
    ck.save_agent(tmp_path / "s.npz", small)
    other = agent_for("acrobot")
    before = other.clustering.layers[0].w.copy()
    arrays, meta = ck.load_arrays(tmp_path / "s.npz")
    with pytest.raises(ck.CheckpointError, match=r"shape|layer"):
        ck.restore_into(other, arrays, meta)
    np.testing.assert_array_equal(other.clustering.layers[0].w, before)


def test_no_pickle_in_the_file(tmp_path):
    a = agent_for("cart_pole")
    ck.save_agent(tmp_path / "a.npz", a)
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        assert all(z[k].dtype != object for k in z.files)


# -- hostile files (issue 16): every problem one CheckpointError, nothing read unbounded ----------
def _train_state():
    """A seed's arrays and metadata as feast-rl train writes them (with its episodes' history)."""
    from feast_rl_ros.config import load_preset
    from feast_rl_ros.experiments.runner import train

    return train(load_preset("cart_pole"), 5, 1).states[0]


def _forge(path, arrays, meta, version=2):
    """A checkpoint with ``meta`` as given and a checksum that fits it (as a forger would)."""
    import hashlib
    import json

    doc = json.loads(json.dumps({**meta, "format": ck.FORMAT, "version": version}))
    if version == 2:
        doc["sha256"] = ck._digest(arrays, doc)
    else:  # version 1 as written before issue 16: the arrays' bytes only
        h = hashlib.sha256()
        for name in sorted(arrays):
            a = np.ascontiguousarray(arrays[name])
            h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode())
            h.update(a.tobytes())
        doc["sha256"] = h.hexdigest()
    np.savez(path, **arrays, __meta__=np.array(json.dumps(doc)))


def test_version_1_checkpoints_are_still_read(tmp_path):
    arrays, meta = _train_state()
    old = tmp_path / "v1.npz"
    _forge(old, arrays, meta, version=1)
    got, m = ck.load_arrays(old)
    assert m["version"] == 1 and m["lengths"] == meta["lengths"]
    assert all(np.array_equal(got[k], arrays[k]) for k in arrays)


def test_checkpoints_written_before_a_rename_are_still_read(tmp_path):
    """A checkpoint from before 'learn' became 'plasticity' loads with the same setting (the
    package wrote it; a user's file with the old name is refused with a hint instead)."""
    arrays, meta = _train_state()
    meta["clustering"] = {("learn" if k == "plasticity" else k): v
                          for k, v in meta["clustering"].items()}
    meta["clustering"]["learn"] = False
    old = tmp_path / "seed_0.npz"
    _forge(old, arrays, {**meta, "kind": "agent", "batch": 1})
    agent, _ = ck.load_agent(old)
    assert agent.clustering.cfg.plasticity is False


def test_edited_metadata_breaks_the_checksum(tmp_path):
    import json
    import zipfile

    path = tmp_path / "seed_0.npz"
    ck.save_arrays(path, *_train_state())
    with np.load(path) as z:
        doc = json.loads(str(z["__meta__"]))
        kept = {k: z[k] for k in z.files if k != "__meta__"}
    doc["lengths"] = doc["lengths"] + [200_000] * 5  # fabricated rows
    edited = tmp_path / "edited.npz"
    np.savez(edited, **kept, __meta__=np.array(json.dumps(doc)))
    assert zipfile.is_zipfile(edited)
    with pytest.raises(ck.CheckpointError, match="checksum mismatch"):
        ck.load_arrays(edited)


@pytest.mark.parametrize("edit, fragment", [
    (lambda m: {**m, "lengths": m["lengths"] + [200_000] * 5, "returns": m["returns"] + [1.0] * 5},
     "lists 10 episodes where the agent has learned 5"),
    (lambda m: {**m, "lengths": 7}, "'lengths' is not a list"),
    (lambda m: {k: v for k, v in m.items() if k != "lengths"}, "'lengths' is not a list"),
    (lambda m: {**m, "lengths": [1e300] * 5}, "'lengths' is not a list"),
    (lambda m: {**m, "returns": m["returns"][:-1]}, "'returns' is not 5 finite"),
    (lambda m: {**m, "returns": [float("nan")] * 5}, "'returns' is not 5 finite"),
    (lambda m: {**m, "rng": [{"bit_generator": "PCG64", "state": 3}]}, "'rng' is not one"),
    (lambda m: {**m, "env_rng": {"state": [[[[]]]]}}, "'env_rng' is not a generator"),
    (lambda m: {**m, "batch": 2**70}, "'batch' is not a count"),
    (lambda m: {**m, "interrupted": "yes"}, "'interrupted' is not true or false"),
    (lambda m: {**m, "clustering": [1]}, "'clustering' is not a mapping"),
])
@pytest.mark.parametrize("version", [1, 2])
def test_forged_metadata_is_refused_field_by_field(tmp_path, edit, fragment, version):
    arrays, meta = _train_state()
    forged = tmp_path / "forged.npz"
    _forge(forged, arrays, edit(meta), version)
    with pytest.raises(ck.CheckpointError, match=fragment):
        ck.load_arrays(forged)


def test_deep_json_metadata_is_one_refusal(tmp_path):
    import json

    arrays, meta = _train_state()
    text = json.dumps({**meta, "format": ck.FORMAT, "version": 1})
    deep = tmp_path / "deep.npz"
    np.savez(deep, **arrays, __meta__=np.array(text[:-1] + ', "x": ' + "[" * 100_000
                                               + "]" * 100_000 + "}"))
    with pytest.raises(ck.CheckpointError, match="corrupted metadata"):
        ck.load_arrays(deep)


def zip_bomb(path, nbytes):
    """An ``.npz`` whose one member unpacks to ``nbytes`` of zeros (a float64 array), packed to
    about a thousandth of that."""
    import zipfile

    header = f"{{'descr': '<f8', 'fortran_order': False, 'shape': ({nbytes // 8},), }}".encode()
    header = (b"\x93NUMPY\x01\x00" + (len(header) + 1).to_bytes(2, "little") + header + b"\n")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf, \
            zf.open("w.npy", "w", force_zip64=True) as m:
        m.write(header)
        chunk = bytes(2**24)
        for _ in range(nbytes // len(chunk)):
            m.write(chunk)
    return path


def test_a_small_file_with_a_huge_member_is_refused_unread(tmp_path):
    import resource
    import time

    bomb = zip_bomb(tmp_path / "bomb.npz", ck.MAX_BYTES + 2**25)
    assert bomb.stat().st_size < ck.MAX_BYTES // 100
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.monotonic()
    with pytest.raises(ck.CheckpointError, match="unpacked; a checkpoint may hold at most"):
        ck.load_arrays(bomb)
    assert time.monotonic() - t0 < 0.5
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 50_000  # kB: unread


@pytest.mark.parametrize("make, fragment", [
    (lambda p: os.mkfifo(p), r"is a FIFO \(named pipe\)"),
    (lambda p: p.mkdir(), "is a directory"),
    (lambda p: p.symlink_to(p), "is a symlink loop"),
    (lambda p: p.write_bytes(b"PK\x03\x04" + b"\0" * 100), "unreadable or truncated"),
])
def test_a_path_that_is_no_checkpoint_file_is_named(tmp_path, make, fragment):
    path = tmp_path / "seed_0.npz"
    make(path)
    with pytest.raises(ck.CheckpointError, match=fragment):
        ck.load_arrays(path)
