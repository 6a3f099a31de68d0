"""Thread names as the OS shows them (/proc/self/task/<tid>/comm, what top -H reads)."""

import sys
import threading

import pytest

from omniball_common.thread_names import OS_NAME_BYTES, show_to_os

pytestmark = pytest.mark.skipif(not sys.platform.startswith('linux'),
                                reason='thread names in /proc are Linux only')


def os_name(thread: threading.Thread) -> str:
    with open(f'/proc/self/task/{thread.native_id}/comm', encoding='ascii') as comm:
        return comm.read().rstrip('\n')


def test_show_to_os_succeeds_naming_a_running_thread():
    release = threading.Event()
    thread = threading.Thread(target=release.wait, name='control-loop')
    thread.start()
    try:
        inherited = os_name(thread)
        assert inherited != 'control-loop'        # Python 3.11 alone does not tell the OS
        assert show_to_os(thread)
        assert os_name(thread) == 'control-loop'
        assert show_to_os(thread, 'can-notifier')
        assert os_name(thread) == 'can-notifier'
        # Linux keeps 15 bytes: the rest of a long name is cut, not refused.
        assert show_to_os(thread, 'a-name-longer-than-fifteen-bytes')
        assert os_name(thread) == 'a-name-longer-t' and OS_NAME_BYTES == 15
    finally:
        release.set()
        thread.join()


def test_show_to_os_fails_softly_for_a_thread_that_ended_or_never_started():
    thread = threading.Thread(target=lambda: None, name='gone')
    assert not show_to_os(thread)                  # not started: no native id yet
    thread.start()
    thread.join()
    assert not show_to_os(thread)                  # ended: its id may be another's now
