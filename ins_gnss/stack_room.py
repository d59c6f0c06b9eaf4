"""Room on the interpreter's data stack for a deep, repetitive call tree (with_stack_room).

CPython 3.11 and 3.12 keep the frames of a thread in chunks (16 KB at first) and free a chunk
as soon as its last frame returns, so a loop whose calls cross a chunk's end maps and unmaps a
chunk at every call: an mmap, a munmap and their page faults, tens of microseconds each time in a
process with threads (the other cores' TLBs are flushed). CPython's issue tracker has it as
"Calls across stack chunks perform badly"; 3.13 and 3.14 keep one chunk in reserve. Two places
in a run cross chunk ends thousands of times: the imports (importlib's nested frames; `ins-gnss
run`'s import of the package, filterpy and scipy mapped and unmapped about 4,700 chunks, about
0.3 s of CPU here) and the engine's loop, whose call tree is deeper than what the first chunk
has left (the 15-min 200 Hz aircraft log: 0 to 29,000 chunks by where the caller's frames end,
counted with strace).

with_stack_room(f, *args) calls f from a frame that declares STACK_ROOM_SLOTS slots of
evaluation stack (its code's co_stacksize, set below; it uses 3). A frame of 4,200 slots (34 KB)
fits in no 16 or 32 KB chunk, so its call starts a 64 KB chunk with about 30 KB free after it,
room for either tree: one chunk mapped for the imports, 64 munmaps in the whole aircraft run.
Python 3.10 (a frame object per call) allocates the slots once per call.
"""
from __future__ import annotations

STACK_ROOM_SLOTS = 4200        # evaluation-stack slots (8 bytes) with_stack_room's frame declares


def with_stack_room(f, *args):
    """f(*args), its frames in a data-stack chunk of their own (module docstring).

    Parameters
    ----------
    f : callable
        Called with `args`.

    Returns
    -------
    object
        What f returns (what it raises propagates).
    """
    return f(*args)


with_stack_room.__code__ = with_stack_room.__code__.replace(co_stacksize=STACK_ROOM_SLOTS)
