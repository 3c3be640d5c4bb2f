"""Which ULog timestamps (µs since PX4 boot) are damage: the plausibility rules every reader of a
ULog applies to a topic's ``timestamp`` field, without the salvage walks of a damaged file.
"""

from __future__ import annotations

import numpy as np

#: No sample log spans more than a week; a timestamp further from the log start is damaged.
PLAUSIBLE_SPAN_US = 7 * 86_400_000_000
#: A timestamp this far (µs) ahead of both its topic's neighbours (or behind both) is damaged.
SPIKE_US = 60_000_000


def _median(values: np.ndarray) -> float:
    """``np.median`` of finite floats without its NaN check, which imports ``numpy.ma`` (~20 ms of
    every conversion's start-up)."""
    count = len(values)
    middle = count // 2
    if count % 2:
        return float(np.partition(values, middle)[middle])
    low, high = np.partition(values, (middle - 1, middle))[middle - 1:middle + 1]
    return float((low + high) / 2.0)


def spikes(stamps_us: np.ndarray) -> np.ndarray:
    """Mask of damaged timestamps (µs since boot) in one topic's file order.

    A stamp is damaged when it is more than :data:`SPIKE_US` ahead of both neighbours or behind
    both (a topic's time runs forward). The first stamp never is (real logs have out-of-order
    ends). The last one is when it is ahead of the one before by more than a minute and by 1000 of
    the topic's median steps. With fewer than 3 stamps, none is.

    Notes
    -----
    A topic whose stamps never decrease has no interior spike (being ahead of the next stamp, or
    behind the previous one, needs a decrease), so only its last step is looked at; the median is
    computed only when that step is over a minute.
    """
    s = np.asarray(stamps_us, dtype=np.uint64).astype(np.float64)  # float: no wrap-around
    mask = np.zeros(len(s), dtype=bool)
    if len(s) < 3:
        return mask
    gaps = np.diff(s)
    last_gap = gaps[-1]
    if gaps.min() >= 0.0 and not last_gap > SPIKE_US:
        return mask
    d_prev = gaps[:-1]  # interior: against the one before and the one after
    d_next = -gaps[1:]
    mask[1:-1] = ((d_prev > SPIKE_US) & (d_next > SPIKE_US)) | (
        (d_prev < -SPIKE_US) & (d_next < -SPIKE_US))
    if last_gap > SPIKE_US:  # a last stamp far ahead: a spike when 1000 typical steps and a minute
        mask[-1] = last_gap > 1000 * _median(gaps[:-1])
    return mask


def plausible_stamps_us(stamps_us: np.ndarray, start_us: int,
                        previous_us: int) -> tuple[np.ndarray, int, int]:
    """Replace damaged timestamps (µs since boot) by the previous plausible one.

    A timestamp more than :data:`PLAUSIBLE_SPAN_US` after the log start cannot be real (no sample
    log comes near it; random bytes almost always do), nor can one more than a minute ahead of
    (or behind) both its neighbours in the topic (:func:`spikes`): the message is kept, its MCAP
    log_time is the topic's previous plausible timestamp (``previous_us`` before the first).

    Parameters
    ----------
    stamps_us:
        One topic's ``timestamp`` column in file order (µs since boot).
    start_us:
        The log's start timestamp (µs since boot).
    previous_us:
        The topic's last plausible stamp before this batch (the log start for its first).

    Returns
    -------
    (stamps, last, fixed)
        Cleaned uint64 stamps, the last plausible stamp (carry it to the next batch), how many
        were replaced.
    """
    stamps = np.asarray(stamps_us, dtype=np.uint64)
    if not len(stamps):
        return stamps, previous_us, 0
    limit = np.uint64(start_us + PLAUSIBLE_SPAN_US)
    if stamps.max() > limit:
        bad = stamps > limit
        bad |= spikes(np.where(bad, np.uint64(start_us), stamps))
    else:
        bad = spikes(stamps)
    fixed = int(np.count_nonzero(bad))
    if fixed:
        index = np.where(~bad, np.arange(len(stamps)), -1)
        np.maximum.accumulate(index, out=index)
        stamps = np.where(index >= 0, stamps[np.maximum(index, 0)], np.uint64(previous_us))
    return stamps, int(stamps[-1]), fixed
