"""The paper-beside-ours table on stored runs with known answers."""

import numpy as np

from feast_rl_ros.experiments.claims import ablation_claims, curve_claims, markdown
from feast_rl_ros.experiments.store import RunResult, write_csv


def _store(runs, tag, means, episodes, first_seed=0):
    rng = np.random.default_rng(0)
    lengths = [list(np.clip(np.round(m + rng.normal(0, 1, episodes)), 1, 500).astype(int))
               for m in means]
    write_csv(runs / f"{tag}.csv", RunResult(seeds=list(range(first_seed, first_seed + len(means))),
                                             lengths=lengths,
                                             returns=[[float(x) for x in r] for r in lengths]))


def test_ablation_rows_compare_with_the_paper_and_test_the_effects(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    rng = np.random.default_rng(1)
    _store(runs, "ablation_cart_pole_proposed_30x2000", rng.normal(460, 52, 30), 1000)
    _store(runs, "ablation_cart_pole_no_td_30x2000", rng.normal(460, 52, 30), 1000)  # no effect
    _store(runs, "ablation_cart_pole_proposed_30x2000_s1000", rng.normal(300, 52, 30), 1000, 1000)
    claims = {c.statement: c for c in ablation_claims(runs)}
    prop = claims["cart_pole proposed: average latency, last 1000 of 2000 episodes"]
    paper_seeds, held_out = prop.outcomes
    assert paper_seeds.verdict == "no significant difference" and paper_seeds.p > 0.05
    assert paper_seeds.block == "seeds 0-29" and held_out.block == "held out 1000-1029"
    assert held_out.verdict == "short of the paper" and held_out.p < 0.05
    no_td = claims["cart_pole no_td: average latency, last 1000 of 2000 episodes"]
    assert [o.verdict for o in no_td.outcomes] == ["better than the paper"]  # no held-out run
    effect = claims["cart_pole: no_td significantly worse than proposed"]
    assert effect.paper.startswith("yes") and effect.outcomes[0].ours.startswith("no")
    assert effect.outcomes[0].verdict == "not reproduced"
    text = markdown(list(claims.values()))
    assert "| seeds 0-29 |" in text and "| held out 1000-1029 |" in text
    assert "matches" not in text


def test_curve_claims(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    _store(runs, "acrobot_proposed_10x1000", np.linspace(120, 140, 10), 100)
    _store(runs, "acrobot_tac_10x1000", np.full(10, 480.0), 100)
    _store(runs, "mountain_car_proposed_10x1000", np.linspace(150, 160, 10), 100)
    _store(runs, "mountain_car_tac_10x1000", np.linspace(150.5, 160.5, 10), 100)
    c = {x.statement.split(":")[0]: x for x in curve_claims(runs)}
    assert [o.verdict for o in c["Acrobot"].outcomes] == ["reproduced"]
    assert c["MountainCar"].outcomes[0].verdict == "reproduced: no significant difference"
    assert "| Fig. 13 |" in markdown(list(c.values()))
