"""``yamabico sim`` with a fault that keeps the simulated devices from opening: exit 2 and
one line, as ``yamabico daemon`` does."""

from __future__ import annotations

import pytest

from tools.cli.main import main


@pytest.mark.parametrize(("hal", "faults", "words"), [
    ("sim-can", "bus_off", "sent no heartbeat"),
    ("sim-can", "motor_stall=left", "CURRENT_LIMIT_VIOLATION"),
    ("sim-serial", "port_unplugged", "cannot open"),
])
def test_a_device_that_cannot_be_opened_exits_2_with_one_line(
        capsys: pytest.CaptureFixture[str], hal: str, faults: str, words: str) -> None:
    code = main(["sim", "--map", "office", "--start", "17.6,6.3,0", "--goal", "22.45,13.5,90",
                 "--hal", hal, "--faults", faults])
    out, err = capsys.readouterr()
    assert code == 2
    assert out == ""  # no summary: the mission never started
    assert err.count("\n") == 1 and err.startswith(f"error: {hal}: ") and words in err, err
