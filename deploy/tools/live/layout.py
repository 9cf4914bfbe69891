"""The Foxglove layout shipped as ``deploy/tools/live/foxglove_layout.json``, written by
foxglove-sdk's typed layout classes (``foxglove.layouts``) so that panel and field names are
the SDK's, not hand-typed JSON; a test checks that the shipped file is what this module writes.

``python -m dgmem.tools.live.layout [--actors N] [--envs K] [--out FILE]`` writes it (the shipped
one is for ``dgmem up``'s two default actors at the default ``sim.envs_per_actor``, robots
``actor0-0`` .. ``actor1-3``; for other counts, write one with ``--actors`` and ``--envs``).
In Foxglove: Layouts -> Import from file.

Panels: a 3-D view (top-down over the map, fixed frame ``map``) with the graph scene, the
actors' markers and poses and the house grid; each actor's camera; the map image; plots of
nodes, reward and success, steps/s and policy version (``/dgmem/training``); the view's own
counts as raw messages.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import foxglove.layouts as fl

SHIPPED = Path(__file__).resolve().parent / "foxglove_layout.json"
COLORS = ("#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948")


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=v, label=label, color=COLORS[i % len(COLORS)],
                             timestamp_method="receiveTime", enabled=True)
               for i, (v, label) in enumerate(series)],
        show_legend=True, legend_display="top"))


def env_ids(actors: int, envs: int) -> list[str]:
    """The robots ``dgmem up --actors N`` draws: ``actor<i>``, or with K > 1 envs per actor
    ``actor<i>-<k>`` (each env its own robot in the view)."""
    return [f"actor{i}" if envs == 1 else f"actor{i}-{k}" for i in range(actors)
            for k in range(envs)]


def layout(actors: int = 2, envs: int | None = None) -> fl.Layout:
    """The dgmem live layout for actors ``actor0`` .. ``actor<actors-1>`` of ``envs`` envs
    each (default ``sim.envs_per_actor``): every robot's pose in the 3-D panel, the camera of
    each actor's first env (K cameras per actor would crowd the layout; add panels in
    Foxglove for the others)."""
    if envs is None:
        from dgmem.ops.config import load_full_config
        envs = load_full_config().sim.envs_per_actor
    ids = env_ids(actors, envs)
    firsts = env_ids(actors, envs)[::envs]
    topics: dict[str, fl.BaseRendererTopicSettings] = {
        "/dgmem/graph/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        # recordings only: the changes since the last whole graph (deploy/ops/recorder.py)
        "/dgmem/graph/scene_changes": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        "/dgmem/actors/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        "/dgmem/map/grid": fl.BaseRendererGridTopicSettings(visible=True),
    }
    for a in ids:
        topics[f"/dgmem/{a}/pose"] = fl.BaseRendererPoseTopicSettings(visible=True)
    three_d = fl.ThreeDeePanel(title="graph over the house", config=fl.ThreeDeeConfig(
        fixed_frame="map", follow_tf="map", follow_mode="follow-none", topics=topics,
        camera_state=fl.ThreeDeeCameraState(distance=25.0, perspective=False, phi=0.0,
                                            target=(0.0, 0.0, 0.0), theta_offset=0.0)))
    cameras = [fl.SplitItem(content=fl.ImagePanel(
        title=f"{a} camera",
        config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic=f"/dgmem/{a}/camera"))))
        for a in firsts]
    cameras.append(fl.SplitItem(content=fl.ImagePanel(
        title="house map (ground truth)",
        config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic="/dgmem/map/image")))))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_plot("graph", [("/dgmem/training.nodes", "nodes"),
                                             ("/dgmem/training.edges", "edges")])),
        fl.SplitItem(content=_plot("reward and success",
                                   [("/dgmem/training.reward", "reward per step"),
                                    ("/dgmem/training.success", "goal success")])),
        fl.SplitItem(content=_plot("speed and policy",
                                   [("/dgmem/training.steps_per_s", "env steps/s"),
                                    ("/dgmem/training.version", "policy version")])),
        fl.SplitItem(content=fl.RawMessagesPanel(title="live view counts",
                                                 config=fl.RawMessagesConfig(
                                                     topic_path="/dgmem/live/stats"))),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=3, content=three_d),
            fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="row",
                                                                 items=cameras)),
        ])),
        fl.SplitItem(proportion=2, content=plots),
    ]))


def layout_json(actors: int = 2, envs: int | None = None) -> str:
    """The layout as Foxglove imports it, indented for review."""
    return json.dumps(json.loads(layout(actors, envs).to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dgmem.tools.live.layout",
                                description="write dgmem's Foxglove layout")
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--envs", type=int, default=None, help="envs per actor (default "
                                                           "sim.envs_per_actor)")
    p.add_argument("--out", default=str(SHIPPED))
    args = p.parse_args(argv)
    if not 1 <= args.actors <= 64:
        p.error(f"--actors must be in 1..64, got {args.actors}")
    if args.envs is not None and not 1 <= args.envs <= 64:
        p.error(f"--envs must be in 1..64, got {args.envs}")
    Path(args.out).write_text(layout_json(args.actors, args.envs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
