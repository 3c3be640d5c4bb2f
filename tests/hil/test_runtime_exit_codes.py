"""Run-time failures of the vehicle and the PX4 bridge exit 3 with one line, not 2 (bad input)."""

from __future__ import annotations

import socket

from flatuav.cli import main


def test_bridge_without_px4_exits_3(tmp_path, capsys) -> None:
    code = main(["hil", "--port", "0", "--connect-timeout", "0.3", "-o", str(tmp_path / "h.mcap")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3
    assert err[-1].startswith("error: ") and "Traceback" not in "\n".join(err), err
    assert "no PX4 connected" in err[-1] and "log closed" in err[-1]


def test_sim_on_a_taken_port_exits_3(tmp_path, capsys) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("0.0.0.0", 0))
        port = taken.getsockname()[1]
        code = main(["sim", "--api-port", str(port), "--no-gcs", "--duration", "1",
                     "-o", str(tmp_path / "s.mcap")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3
    assert err[-1].startswith("error: ") and "--api-port" in err[-1], err
    assert "Traceback" not in "\n".join(err)


def test_bad_option_is_still_input_error(tmp_path) -> None:
    assert main(["sim", "--api-remote", "nohost", "-o", str(tmp_path / "s.mcap")]) == 2
