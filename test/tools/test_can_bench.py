"""``matter-transport bench can`` runs and prints its figures (timing is never asserted)."""
from mt_robot.tools.cli import main


def test_bench_can_prints_every_section(capsys):
    assert main(["bench", "can", "--duration", "0.2", "--actuators", "6", "--no-node"]) == 0
    out = capsys.readouterr().out
    for section in ("codec", "python-can virtual, raw", "bare loop", "driver core, 1 bus",
                    "driver core, 3 buses"):
        assert f"\n{section}\n" in out
    for figure in ("pack_frames_per_s", "send_us", "on_time_percent", "cpu_p50_ms",
                   "latency_p99_ms", "bus_load_percent"):
        assert figure in out
