import json

import numpy as np

from feast_rl_ros.cli import main
from feast_rl_ros.experiments.render import first_layer


def test_render_from_a_checkpoint_and_from_a_state_message(tmp_path):
    assert main(["train", "--episodes", "5", "--out", str(tmp_path / "run"), "--workers", "1"]) == 0
    ck = tmp_path / "run" / "checkpoints" / "seed_0.npz"
    assert main(["render", str(ck), "--out", str(tmp_path / "a.png")]) == 0
    assert (tmp_path / "a.png").stat().st_size > 5000
    w, theta, wins = first_layer(ck)
    assert w.shape == (1, 100, 4) and theta.shape == wins.shape == (1, 100)
    msg = {"layers": [{"shape": [6, 20, 1], "w": np.linspace(0, 1, 120).tolist(),
                       "theta": [0.05] * 120, "wins": list(range(120))}]}
    (tmp_path / "s.json").write_text(json.dumps(json.dumps(msg)))  # as `--field data` echoes it
    assert main(["render", str(tmp_path / "s.json"), "--out", str(tmp_path / "b.png")]) == 0
    assert first_layer(tmp_path / "s.json")[0].shape == (6, 20, 1)
