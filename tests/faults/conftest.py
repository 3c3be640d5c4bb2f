"""Good inputs of the fault suite, made once per session: the shipped example, a PLAN.json from
``flatuav plan``, small real ULogs (copied from the read-only sample folder), an MCAP from
``flatuav convert``, a tlog, a servo CSV from ``flatuav export`` and the packaged TOMLs.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

import faultkit  # noqa: E402


def _cli(argv: list[str]) -> None:
    from flatuav.cli import main

    code = main(argv)
    assert code == 0, f"flatuav {' '.join(argv)} exited {code} while making the fault suite's good inputs"


@pytest.fixture(scope="session")
def goods(tmp_path_factory) -> dict[str, Path]:
    """Kind -> a good file of that kind (read-only copies; cases copy them again before damaging)."""
    from flatuav.examples import example_path

    data = faultkit.sample_ulog_dir()
    if not (data / faultkit.SMALL_ULOG).is_file():
        pytest.skip(f"sample data {data} absent (set FLATUAV_SAMPLE_DATA)")
    root = tmp_path_factory.mktemp("fault-goods")
    repo = Path(__file__).resolve().parents[2]
    g = {
        "spec": root / "spec.toml",
        "vehicle": root / "vehicle.toml",
        "gains": root / "gains.toml",
        "calibration": root / "calibration.toml",
        "ulog": root / "log.ulg",
        "tiny_ulog": root / "tiny.ulg",
        "big_ulog": root / "big.ulg",
        "medium_ulog": root / "medium.ulg",
        "tlog": root / "log.tlog",
        "png": root / "image.png",
        "campaign": root / "campaign.toml",
    }
    shutil.copyfile(example_path("paper_grasp"), g["spec"])
    shutil.copyfile(repo / "planning" / "data" / "default_vehicle.toml", g["vehicle"])
    shutil.copyfile(repo / "hil" / "data" / "default_gains.toml", g["gains"])
    shutil.copyfile(repo / "firmware_bridge" / "data" / "servo_calibration.toml", g["calibration"])
    shutil.copyfile(data / faultkit.SMALL_ULOG, g["ulog"])
    shutil.copyfile(data / faultkit.TINY_ULOG, g["tiny_ulog"])
    shutil.copyfile(data / faultkit.BIG_ULOG, g["big_ulog"])
    shutil.copyfile(data / faultkit.MEDIUM_ULOG, g["medium_ulog"])
    shutil.copyfile(data / faultkit.TLOG, g["tlog"])
    g["png"].write_bytes(faultkit.tiny_png())
    g["campaign"].write_text(faultkit.CAMPAIGN_SPEC)
    g["plan"] = root / "PLAN.json"
    _cli(["plan", str(g["spec"]), "-o", str(g["plan"])])
    g["mcap"] = root / "log.mcap"
    _cli(["convert", str(g["ulog"]), "-o", str(g["mcap"]), "-q"])
    g["servo_csv"] = root / "servo.csv"
    _cli(["export", str(g["plan"]), "--servo", str(g["servo_csv"])])
    for path in g.values():
        path.chmod(0o444)
    return g
