"""The env settings: no code from configuration, and the time-limit reading."""

import numpy as np
import pytest

from feast_rl_ros.core.params import ParamError
from feast_rl_ros.envs import EnvBatch, EnvConfig, check_env_id, make_env


def test_a_module_env_id_is_refused_unless_listed(tmp_path, monkeypatch):
    (tmp_path / "evilmod.py").write_text("import pathlib\npathlib.Path('ran').write_text('x')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for make in (lambda c: make_env(c), lambda c: EnvBatch(c, 2)):
        with pytest.raises(ParamError, match="env_modules"):
            make(EnvConfig(env_id="evilmod:CartPole-v1"))
    assert not (tmp_path / "ran").exists()
    with pytest.raises(ParamError, match="env_modules"):
        EnvConfig(env_id="evilmod:X", env_modules="othermod").validate()
    check_env_id("evilmod:X", "othermod, evilmod")  # listed: allowed (nothing imported here)


@pytest.mark.parametrize("batch", [1, 3])
def test_time_limit_as_terminal(batch):
    flags = {}
    for reading in ("truncate", "terminal"):
        env = EnvBatch(EnvConfig(env_id="Acrobot-v1", max_episode_steps=5, time_limit=reading),
                       batch)
        env.reset()
        for _ in range(5):
            _, _, term, trunc = env.step(np.ones((batch, 1), dtype=np.int64),
                                         np.ones(batch, dtype=bool))
        flags[reading] = (term.copy(), trunc.copy())
    assert flags["truncate"][1].all() and not flags["truncate"][0].any()
    assert flags["terminal"][0].all() and not flags["terminal"][1].any()
