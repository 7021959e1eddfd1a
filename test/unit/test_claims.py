"""The paper-beside-ours table on stored runs with known answers."""

import numpy as np

from feast_rl_ros.experiments.claims import ablation_claims, curve_claims, markdown
from feast_rl_ros.experiments.runner import RunResult, write_csv


def _store(runs, tag, means, episodes):
    rng = np.random.default_rng(0)
    lengths = [list(np.clip(np.round(m + rng.normal(0, 1, episodes)), 1, 500).astype(int))
               for m in means]
    write_csv(runs / f"{tag}.csv", RunResult(seeds=list(range(len(means))), lengths=lengths,
                                             returns=[[float(x) for x in r] for r in lengths]))


def test_ablation_rows_compare_with_the_paper_and_test_the_effects(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    rng = np.random.default_rng(1)
    _store(runs, "ablation_cart_pole_proposed_30x2000", rng.normal(460, 52, 30), 1000)
    _store(runs, "ablation_cart_pole_no_td_30x2000", rng.normal(460, 52, 30), 1000)  # no effect
    claims = {c.statement: c for c in ablation_claims(runs)}
    prop = claims["cart_pole proposed: average latency, last 1000 of 2000 episodes"]
    assert prop.verdict == "matches" and prop.p > 0.05 and "seeds 0-29" in prop.ours
    assert claims["cart_pole no_td: average latency, last 1000 of 2000 episodes"].verdict == "better"
    effect = claims["cart_pole: no_td significantly worse than proposed"]
    assert effect.paper.startswith("yes") and effect.ours.startswith("no")
    assert effect.verdict == "not reproduced"


def test_curve_claims(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    _store(runs, "acrobot_proposed_10x1000", np.linspace(120, 140, 10), 100)
    _store(runs, "acrobot_tac_10x1000", np.full(10, 480.0), 100)
    c = curve_claims(runs)
    assert [x.verdict for x in c] == ["reproduced"] and c[0].where == "Fig. 13"
    assert "| Fig. 13 |" in markdown(c)
