"""stack_room.with_stack_room: f's result and exceptions pass through a frame that declares
STACK_ROOM_SLOTS slots (a data-stack chunk of its own on CPython 3.11+)."""
import sys

import pytest

from ins_gnss import stack_room


def test_result_and_exceptions_pass_through():
    assert stack_room.with_stack_room(lambda a, b: (a, b), 1, "x") == (1, "x")
    with pytest.raises(KeyError, match="k"):
        stack_room.with_stack_room(lambda: {}["k"])


def test_frame_declares_more_than_a_32_kb_chunk_holds():
    code = stack_room.with_stack_room.__code__
    assert code.co_stacksize == stack_room.STACK_ROOM_SLOTS
    assert 8 * stack_room.STACK_ROOM_SLOTS > 32 * 1024     # so its call starts a 64 KB chunk


def test_deep_calls_inside_run():
    def depth(n):
        return 0 if n == 0 else 1 + depth(n - 1)
    assert stack_room.with_stack_room(depth, 200) == 200
    assert stack_room.with_stack_room(sys._getframe().f_code.co_name.upper) == \
        "TEST_DEEP_CALLS_INSIDE_RUN"
