"""``python -m dgmem.tools.live``: the live view as a process (``dgmem up --live`` starts it)."""

from dgmem.common.service import run_main
from dgmem.tools.live.view import main

run_main(main)
