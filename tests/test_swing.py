"""Acrobot's swing and the bootstrap's horizon: the simulator's property, the escape measure, the committed scan."""

import numpy as np
import pandas as pd

from paperlib.control import swing


def test_the_first_actions_effect_on_the_height_is_least_near_half_a_swing_and_most_near_a_quarter():
    """Acrobot's links swing with a period of about 13 steps: a torque's effect on the tip's height n steps
    later peaks near a quarter of it and is smallest near half of it (and is small at n = 1)."""
    s = swing.height_sensitivity(horizons=range(1, 15), episodes=5).set_index("horizon")["height"]
    assert s.loc[2:6].idxmax() in (3, 4, 5) and s.loc[5:9].idxmin() in (6, 7, 8)
    assert s.loc[5:9].min() < 0.5 * s.loc[2:6].max() and s.loc[1] < 0.5 * s.loc[2:6].max()
    assert s.loc[9:12].max() > 1.5 * s.loc[5:9].min()  # and rises again toward three quarters


def test_escape_is_the_first_of_five_episodes_in_a_row_below_the_limit():
    returns = [-500.0] * 7 + [-300, -500] + [-200.0] * 6
    table = pd.DataFrame({"critic": "c", "horizon": 1, "run": 0, "episode": np.arange(len(returns)), "return": returns})
    row = swing.escape_episodes(table).iloc[0]
    assert row["escape"] == 9 and row["episodes"] == len(returns)
    stuck = table.assign(**{"return": -500.0})
    assert swing.escape_episodes(stuck).iloc[0]["escape"] == len(returns)  # never: the run's length


def test_the_committed_scan_learns_slowest_where_the_action_moves_the_height_least():
    """What 02_planning says on Acrobot, in the committed scan: the median escape falls as the first
    action's effect on the height n steps on rises (a negative rank correlation), slowest near n = 7."""
    escapes, sensitivity = swing.committed_scan()
    med = escapes.groupby("horizon")["escape"].median()
    rho = med.rank().corr(sensitivity.set_index("horizon")["height"].reindex(med.index).rank())
    assert rho < 0 and med.loc[6:8].max() > med.loc[3:4].max()


def test_the_scan_command_writes_its_tables_with_the_code_that_computed_them(tmp_path):
    import json

    from paperlib.runners.cli import main

    assert main(["scan-acrobot", "--runs", "1", "--episodes", "2", "--output-dir", str(tmp_path)]) == 0
    escapes = pd.read_csv(tmp_path / "escapes.csv")
    assert sorted(escapes["horizon"]) == list(swing.SCAN_HORIZONS) and (escapes["episodes"] == 2).all()
    meta = json.loads((tmp_path / "escapes.csv.meta.json").read_text())
    assert meta["engine"] and meta["cpu"] and "commit" in meta and meta["params"]["seed"] == swing.SCAN_SEED
