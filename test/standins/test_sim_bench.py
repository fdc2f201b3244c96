"""``bench sim``'s verdict lines: the medians over the sizes, each size's ratio and N = 8's
real-time factor beside their targets (pure: the rows are given)."""
from mt_sim_bridge.standins.bench_sim import print_verdict

ROWS = [(3, (4800.0, 4800.0), (3000.0, 3100.0), None),     # 0.625
        (6, (2300.0, 2300.0), (1800.0, 1790.0), None),     # 0.78
        (8, (1500.0, 1500.0), (1300.0, 1290.0), None)]     # 0.87, 5.4x real time


def test_bench_sim_verdict_names_the_sizes_that_miss_the_ratio(capsys):
    print_verdict(ROWS)
    assert capsys.readouterr().out.splitlines() == [
        "bridge/raw: median 0.78 (per CPU s 0.78) over N = 3, 6, 8",
        "N = 3 bridge/raw: 0.62 (per CPU s 0.65; target >= 0.75): missed",
        "N = 6 bridge/raw: 0.78 (per CPU s 0.78; target >= 0.75): met",
        "N = 8 bridge/raw: 0.87 (per CPU s 0.86; target >= 0.75): met",
        "N = 8 real-time factor: 5.42 (target >= 10): missed"]


def test_bench_sim_without_n8_judges_no_real_time_factor(capsys):
    print_verdict(ROWS[:2])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and not any("real-time factor" in line for line in lines)
