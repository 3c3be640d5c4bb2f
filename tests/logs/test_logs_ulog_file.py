"""UlogFile (numba walk + numpy decode) against pyulog on every sample log, and its damage report."""

from __future__ import annotations

import numpy as np
import pytest
from pyulog import ULog

from flatuav.errors import InputError
from flatuav.logs.ulog_file import UlogFile


def _sample_logs(sample_data):
    return sorted((sample_data / "ulog").glob("*.ulg"))


def test_every_sample_log_decodes_like_pyulog(sample_data) -> None:
    logs = _sample_logs(sample_data)
    assert len(logs) >= 17
    for path in logs:
        reference = ULog(str(path))
        ours = UlogFile(path, salvage=False)  # salvage off: exactly pyulog's reading
        assert [(d.name, d.multi_id) for d in ours.datasets] == [
            (d.name, d.multi_id) for d in reference.data_list], path.name
        for ref, mine in zip(reference.data_list, ours.datasets, strict=True):
            got = ours.data_dict(mine)
            assert list(got) == list(ref.data), (path.name, ref.name)
            for name, values in ref.data.items():
                assert got[name].tobytes() == values.tobytes(), (path.name, ref.name, name)
        ulog = ours.ulog
        assert ulog.msg_info_dict == reference.msg_info_dict, path.name
        assert ulog.msg_info_multiple_dict == reference.msg_info_multiple_dict, path.name
        assert ulog.initial_parameters == reference.initial_parameters, path.name
        assert ulog.changed_parameters == reference.changed_parameters, path.name
        assert ulog.logged_messages == reference.logged_messages, path.name
        assert ulog.logged_messages_tagged == reference.logged_messages_tagged, path.name
        assert ulog.dropouts == reference.dropouts, path.name
        assert ulog._default_parameters == reference._default_parameters, path.name
        assert ulog.file_corruption == reference.file_corruption, path.name


def test_damage_is_reported_with_offsets(sample_data) -> None:
    ulog_dir = sample_data / "ulog"
    truncated = UlogFile(ulog_dir / "pyulog__sample_2016_orig.ulg", salvage=False)
    assert [(p.offset, p.kind) for p in truncated.problems] == [
        (1081257, "truncated message at end of file")]
    wrong = UlogFile(ulog_dir / "pxrs__corrupt_actuator_armed_wrong_size.ulg", salvage=False)
    kinds = {p.kind: p for p in wrong.problems}
    assert kinds["corrupt message header"].offset == 751530
    assert "all zero bytes" in kinds["corrupt message header"].detail
    assert kinds["data messages of the wrong size skipped"].topic == "actuator_armed"
    utf8 = UlogFile(ulog_dir / "pxrs__corrupt_format_not_utf8.ulg", salvage=False)
    theirs = _pyulog_corrupt_headers(ulog_dir / "pxrs__corrupt_format_not_utf8.ulg")
    assert [p.offset for p in utf8.problems if p.kind.startswith("corrupt")] == theirs
    assert len(theirs) == 2  # two corrupt headers, each followed by pyulog's skip to a sync
    clean = UlogFile(ulog_dir / "pyulog__sample_logging_tagged_and_default_params.ulg")
    assert clean.problems == []


def _pyulog_corrupt_headers(path) -> list[int]:
    """Offsets of the message headers pyulog's own walk finds corrupt (its ``_check_packet_corruption``
    at the file handle's real position: pyulog's debug print of ``curr_file_pos`` lags after a
    resync by the bytes the sync search skipped)."""
    import pyulog

    class Walk(pyulog.ULog):
        corrupt_headers: list[int] = []

        def _check_packet_corruption(self, header):
            bad = super()._check_packet_corruption(header)
            if bad:
                self.corrupt_headers = [*self.corrupt_headers,
                                        self._file_handle.tell() - 3 - header.msg_size]
            return bad

    return Walk(str(path)).corrupt_headers


def test_reading_one_topic_touches_only_its_rows(sample_data) -> None:
    log = UlogFile(sample_data / "ulog" / "pyulog__sample.ulg")
    attitude = log.dataset("vehicle_attitude")
    part = log.decode(attitude, slice(10, 20))
    full = log.decode(attitude)
    assert np.array_equal(part, full[10:20])
    with pytest.raises(KeyError):
        log.dataset("no_such_topic")


@pytest.mark.parametrize("content, message", [
    (b"", "empty file"),
    (b"hello world, this is not a flight log", "not a ULog file"),
    (b"ULog\x01\x12\x35\x01" + bytes(8), "header only"),
])
def test_bad_files_are_input_errors(tmp_path, content, message) -> None:
    path = tmp_path / "bad.ulg"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        UlogFile(path)
