"""A signal that a library turns into an error of its own is still the interruption."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from nashseek.experiments import _interrupt

pytestmark = pytest.mark.skipif(
    threading.current_thread() is not threading.main_thread(), reason="signals: main thread"
)


def test_a_signal_turned_into_another_error_is_still_the_interruption():
    # seen: SIGTERM while matplotlib drew a figure left as "ValueError: Invalid bounding
    # box" with a traceback and exit 1, instead of one line and exit 143
    with pytest.raises(_interrupt.Interrupted) as info:
        with _interrupt.handling():
            try:
                signal.raise_signal(signal.SIGTERM)
                time.sleep(1.0)
            except BaseException:
                raise ValueError("Invalid bounding box") from None
    assert info.value.status == 143 and isinstance(info.value.__cause__, ValueError)


def test_an_error_without_a_signal_is_itself():
    with pytest.raises(ValueError, match="its own"):
        with _interrupt.handling():
            raise ValueError("its own")
