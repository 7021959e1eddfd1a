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
