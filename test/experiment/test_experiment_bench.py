"""``bench experiment``'s figures from its runs (mt_sim_bridge.experiment.bench)."""
from mt_robot.common.benchmark import Timing
from mt_sim_bridge.experiment.bench import print_single


def test_raw_over_trial_is_taken_run_by_run(capsys):
    """Five runs of (trial, simulation, raw stepping): two on a slow VM, one in which it
    sped up between raw stepping and the trial, two fast. Each run's raw / trial is 0.9
    but the straddling one's, and the bench says 0.90 (the ratio of the separate medians
    would be 1.58, a target met by a change of speed)."""
    slow, fast = (0.51, 0.459), (0.29, 0.261)
    runs = [(Timing(t, t), Timing(t, t), Timing(r, r), True)
            for t, r in (slow, slow, (fast[0], slow[1]), fast, fast)]
    print_single(3, runs)
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == "N = 3 raw / trial: 0.90 (per CPU s 0.90; target >= 0.9): met"
    assert "trial 0.290 s" in lines[0] and "raw stepping 0.459 s" in lines[0]
