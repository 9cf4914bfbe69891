"""``dgmem up``: the process supervisor.

Starts the router, the memory service, the learner and N actors as child processes (each with
its own log in ``DIR/logs/``), restarts a crashed child with exponential backoff and gives up
with a clear message after repeated failures, shows live progress (a status line on a
terminal, plain log lines otherwise), and on Ctrl-C, SIGTERM or the step budget stops them in
order: actors first, then the memory service (which commits the graph), then the learner
(which checkpoints), then the recorder and the router. It writes ``DIR/summary.json`` (also
printed as the last line) and PNG plots into ``DIR/plots/``.

Modules: :mod:`.options` (what to run), :mod:`.children` (the child processes),
:mod:`.startup` (start order and readiness), :mod:`.restart` (restart policy),
:mod:`.progress` and :mod:`.status` (metrics and the status line), :mod:`.shutdown` (ordered,
bounded stop), :mod:`.summary` (summary.json and plots), :mod:`.stack` (:func:`up`, tying
them together).
"""

from dgmem.ops.supervisor.options import ROLES, UpOptions, parse_roles
from dgmem.ops.supervisor.progress import Progress
from dgmem.ops.supervisor.restart import RestartPolicy, StackFailed
from dgmem.ops.supervisor.stack import up

__all__ = ["ROLES", "Progress", "RestartPolicy", "StackFailed", "UpOptions", "parse_roles", "up"]
