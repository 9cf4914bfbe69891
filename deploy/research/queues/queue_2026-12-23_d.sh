# The cells of the fourth session of 2026-12-23: the last seeds of the paper's tables, two
# commands side by side on the 2-core machine (three cells at a time); resumable: rerun it and
# finished cells are kept, DAgger resumes from its last finished round (dgmem experiment).
# Run from a checkout: bash deploy/research/queues/queue_2026-12-23_d.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
# DAgger's seed 2 in the apartment and the townhouse (resumed after round 4 of 10)
ex navigate --presets apartment,townhouse --methods dagger --steps 50000 --seeds 2 --jobs 2 &
# beside it, one cell at a time: the exploration table's seed 2 in the studio and the apartment
ex explore --presets townhouse,studio,apartment --steps 50000 --seeds 1,2 &
wait
# then the drift model's row in the studio (its tau 0.3 ran on 2026-12-16)
ex noise --presets studio --steps 20000 --models drift --taus 0.1,0.2 --jobs 2
# started beside the test run: the drift model in a second house (trained; its evaluation was
# stopped at the end of the session: rerunning this evaluates the finished run)
ex noise --presets apartment --steps 50000 --models drift --taus 0.3
# and the four seed-1 curiosity rows written before their policy was recorded (rows moved aside
# first; the reruns reproduce their curves exactly)
ex explore --presets studio,apartment --methods rnd,dp --steps 50000 --seeds 1
