"""Stable-Baselines3 PPO on ``dgmem/ImageNav-v0``, scored on the same episodes as ``dgmem eval``.

Not a dependency of dgmem and not run by CI: install Stable-Baselines3 beside dgmem first
(it reuses the environment's torch)::

    .venv/bin/pip install "stable-baselines3>=2.3"
    .venv/bin/python examples/sb3_imagenav.py --preset studio --steps 20000 --episodes 20

It trains PPO with SB3's ``MultiInputPolicy`` (a small CNN per image: the camera and the goal
image, plus the pose estimate) with the environment's dense reward for ``--steps`` steps,
then runs the trained policy on the first ``--episodes`` episodes of the house's episode set
(``navigation/episodes/<preset>.json``, the episodes ``dgmem eval --episodes-file`` scores)
and
prints success and SPL as one JSON line: compare it with ``dgmem eval --run-dir RUN
--episodes-file navigation/episodes/studio.json --episodes 20`` of a DGMem run of the same
budget.
A short budget like this one is a smoke test of the pipeline, not a tuned baseline: dense
ImageNav PPO needs millions of steps before it learns much (paper, Table II).
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym

import dgmem.envs  # noqa: F401 - registers dgmem/ImageNav-v0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="studio")
    ap.add_argument("--steps", type=int, default=20000, help="PPO environment steps")
    ap.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    ap.add_argument("--max-steps", type=int, default=None,
                    help="training episode length (default eval.max_steps, 500)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", default=None, metavar="ZIP", help="save the trained model")
    args = ap.parse_args()
    try:
        from stable_baselines3 import PPO
    except ImportError:
        raise SystemExit("this example needs Stable-Baselines3: "
                         ".venv/bin/pip install 'stable-baselines3>=2.3'") from None

    env = gym.make("dgmem/ImageNav-v0", preset=args.preset, max_steps=args.max_steps)
    model = PPO("MultiInputPolicy", env, n_steps=256, batch_size=64, learning_rate=2.5e-4,
                seed=args.seed, verbose=1)
    t0 = time.time()
    model.learn(total_timesteps=args.steps, progress_bar=False)
    train_s = time.time() - t0
    if args.save:
        model.save(args.save)
    env.close()

    # the evaluation: episode i of the set, as dgmem eval's episode i (500 steps, 1 m)
    test = gym.make("dgmem/ImageNav-v0", preset=args.preset)
    n = min(args.episodes, len(test.unwrapped.episodes))
    wins, spl = 0, 0.0
    for i in range(n):
        obs, _ = test.reset(options={"episode": i})
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = test.step(int(action))
            done = term or trunc
        wins += bool(info["success"])
        spl += float(info["spl"])
    test.close()
    print(json.dumps({"preset": args.preset, "steps": args.steps, "train_s": round(train_s, 1),
                      "episodes": n, "success": wins / max(1, n), "spl": spl / max(1, n),
                      "episode_source": test.unwrapped.episode_source}))


if __name__ == "__main__":
    main()
