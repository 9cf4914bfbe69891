"""``python -m dgmem.ops.router``: the embedded Zenoh router, as its own child process.

Listens on ``transport.router`` (127.0.0.1 only by default) with multicast scouting off.
Beyond loopback only with TLS (``[transport.tls]``), unless ``--insecure``: one line and exit 2
otherwise. With ``[transport.acl]`` it enforces each identity's rules (``dgmem.common.security``).
"""

from __future__ import annotations

import argparse
import sys
import threading

import zenoh

from dgmem.common import heartbeat
from dgmem.common.errors import DgmemError
from dgmem.common.security import check_listen, endpoint_for
from dgmem.common.signals import stop_on_signals
from dgmem.common.transport import port_in_use, router_config
from dgmem.ops.config import load_full_config


def main() -> int:
    p = argparse.ArgumentParser(prog="python -m dgmem.ops.router")
    p.add_argument("--listen", default=None, metavar="ENDPOINT")
    p.add_argument("--config", default=None)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--insecure", action="store_true",
                   help="allow listening beyond loopback without TLS")
    args = p.parse_args()
    try:
        cfg = load_full_config(args.config, args.set)
        endpoint = args.listen or cfg.transport.router
        check_listen(cfg.transport, endpoint, args.insecure)
        endpoint = endpoint_for(cfg.transport, endpoint)
        if port_in_use(endpoint):
            raise DgmemError(f"cannot listen on {endpoint}: the port is in use")
        stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
        try:
            session = zenoh.open(router_config(cfg.transport, endpoint))
        except zenoh.ZError as exc:
            raise DgmemError(f"the router cannot start on {endpoint}: "
                             f"{str(exc).splitlines()[0] if str(exc) else exc!r}") from None
        with session:
            print(f"router listening on {endpoint}", flush=True)
            while not stop.wait(0.1):
                heartbeat.beat()
    except DgmemError as exc:
        sys.stderr.write(f"dgmem: error: {exc}\n")
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
