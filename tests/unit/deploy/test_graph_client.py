"""``dgmem graph nodes|edges`` ask page by page and join the pages."""

from __future__ import annotations

from dgmem.common.messages import NodeInfo, NodesReply
from dgmem.ops.graph_client import all_pages


def test_all_pages_joins_every_page_of_a_paginated_query():
    nodes = [NodeInfo(id=i, pose=[0.0] * 4, visits=0) for i in range(7)]
    asked = []

    def once(p):
        asked.append(p["offset"])
        lo = p["offset"]
        hi = min(lo + 3, len(nodes))
        return NodesReply(nodes=nodes[lo:hi], total=len(nodes),
                          next=hi if hi < len(nodes) else None)
    got = all_pages(once, {}, "nodes")
    assert [n.id for n in got.nodes] == list(range(7)) and got.next is None
    assert asked == [0, 3, 6]
