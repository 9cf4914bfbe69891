"""``python -m deploy.live``: the live view as a process (``dgmem up --live`` starts it)."""

from common.service import run_main
from deploy.live.view import main

run_main(main)
