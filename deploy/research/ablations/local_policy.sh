#!/usr/bin/env bash
# The local-policy ablations (docs/learning.md, "The local policy in houses"): one variant a
# call, each a `dgmem train` run (resumable: re-running continues from its checkpoint), then
# the edge probe and the images-only navigator with the learned policy on tuning episodes
# (seed 0; HELDOUT=1: the shipped held-out set), results as JSON under
# results/local_policy/<variant>-s<seed>/.
#
#   deploy/research/ablations/local_policy.sh VARIANT STEPS [SEED] [--set k=v ...]
set -euo pipefail
ROOT=${DGMEM_ROOT:-$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)}
DGMEM=${DGMEM:-$ROOT/.venv/bin/dgmem}
variant=$1 steps=$2 seed=${3:-0}
shift 3 || shift $#
run=${RUNS:-$ROOT/runs/ablate}/$variant-s$seed
out=$ROOT/results/local_policy/$variant-s$seed
mkdir -p "$out"
# `dgmem train` on an existing run trains that many steps *more*: a finished run is not
# trained again, an interrupted one trains what its budget still lacks
done_steps=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['env_steps'])" \
  "$run/summary.json" 2>/dev/null || echo 0)
if [ "$done_steps" -lt "$steps" ]; then
  # SEED is the training seed (train.seed), on the preset's own layout; LAYOUT_SEED, when
  # set, builds another layout of the house (dgmem train --seed)
  "$DGMEM" train --scene studio --steps "$((steps - done_steps))" --run-dir "$run" \
    ${LAYOUT_SEED:+--seed "$LAYOUT_SEED"} --set train.seed="$seed" --json "$@" \
    > "$out/train.json" 2>> "$run.log"
fi
"$DGMEM" eval --run-dir "$run" --probe edges --probe-edges 100 --json > "$out/probe.json" 2>> "$run.log"
# tuning episodes (seed 0) unless HELDOUT=1: the house's shipped held-out set (seed 1)
if [ "${HELDOUT:-0}" = 1 ]; then
  episodes=(--episodes-file "$ROOT/navigation/episodes/studio.json")
else
  episodes=(--episodes "${EPISODES:-50}" --seed 0)
fi
"$DGMEM" eval --run-dir "$run" "${episodes[@]}" --json \
  --set eval.odometry=false --set eval.controller=policy > "$out/nav_images.json" 2>> "$run.log"
python3 - "$out" "$run" "$seed" "${HELDOUT:-0}" <<'PY'
import json, sys, pathlib
out, run = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
last = lambda p: json.loads(p.read_text().strip().splitlines()[-1])
rows = [json.loads(x) for x in (run / "learner_log.jsonl").read_text().splitlines()]
def mean(k, n=5):      # over the last n updates that report k (imitation: those with a phase)
    got = [r[k] for r in rows if k in r][-n:]
    return round(sum(got) / len(got), 4) if got else None
probe, nav = last(out / "probe.json"), last(out / "nav_images.json")
tr = json.loads((run / "summary.json").read_text())          # the run's own summary
row = {"variant": out.name, "env_steps": tr["env_steps"], "nodes": tr["nodes"],
       "coverage": tr["coverage"], "steps_per_s": tr["steps_per_s"],
       "entropy": mean("entropy"), "goal_sensitivity": mean("goal_sensitivity"),
       "il_accuracy": mean("il_accuracy"), "il_accuracy_heldout": mean("il_accuracy_heldout"),
       "probe": probe["arrival_rate"], "probe_position": probe["position"]["arrival_rate"],
       "probe_moves": probe["moves"]["arrival_rate"], "probe_turns": probe["turns"]["arrival_rate"],
       "nav_success": nav["success"], "nav_spl": nav["spl"], "episodes": nav["episodes"],
       "nav_success_ci95": nav.get("success_ci95"), "training_seed": int(sys.argv[3]),
       "episode_set": "held-out (shipped, seed 1)" if sys.argv[4] == "1" else "tuning (seed 0)"}
(out / "summary.json").write_text(json.dumps(row, indent=1) + "\n")
print(json.dumps(row))
PY
