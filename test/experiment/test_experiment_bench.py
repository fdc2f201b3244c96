"""``bench experiment``'s figures from its runs (mt_sim_bridge.experiment.bench)."""
from mt_robot.common.benchmark import Timing
from mt_sim_bridge.experiment.bench import print_single


def test_raw_over_trial_is_taken_run_by_run(capsys):
    """Five runs of (trial, simulation, raw stepping): two on a slow VM, one in which it
    sped up between raw stepping and the trial, two fast. Each run's raw / trial is 0.92
    in wall time and 0.89 in CPU time but the straddling one's, and the bench says so (the
    ratios of the separate medians would be 1.53 and 1.48, a target met by a change of
    speed)."""
    slow = (Timing(0.50, 0.45), Timing(0.48, 0.44), Timing(0.46, 0.40))
    fast = (Timing(0.30, 0.27), Timing(0.29, 0.26), Timing(0.276, 0.24))
    straddling = (*fast[:2], slow[2])
    runs = [(*run, True) for run in (slow, slow, straddling, fast, fast)]
    print_single(3, runs)
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        "N = 3, R_g = 0.17, 4 periods: trial 0.300 s (0.270 CPU s; simulation and bag alone "
        "0.290 s) | raw stepping 0.460 s (0.400 CPU s) | same trajectory: yes",
        "N = 3 raw / trial: 0.92 (per CPU s 0.89; target >= 0.9): met"]
