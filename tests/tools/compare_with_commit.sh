#!/usr/bin/env bash
# Run the outputs the restructuring must keep (make demo's evaluate, compare-devices, the two paper
# experiments, evaluate on the linkage ids, the step task and joint control) with an older commit's code
# and with this checkout's, in the same venv, and compare the CSVs byte for byte; then time env.step for both.
#   usage: tests/tools/compare_with_commit.sh 027866e   (from the repo root, after `make setup`)
set -euo pipefail
old=${1:?usage: $0 COMMIT}
root=$(pwd)
py="$root/.venv/bin/python"
wt=$(mktemp -d)/old
git worktree add -q --detach "$wt" "$old"
trap 'git worktree remove --force "$wt"' EXIT
run() {  # $1 = code folder, $2 = out folder
  export PYTHONPATH="$1" MUJOCO_GL=egl
  (cd "$1" && "$py" -m exo_gym evaluate --out "$2/demo" --no-progress > /dev/null
   "$py" -m exo_gym compare-devices --out "$2/compare" > /dev/null
   "$py" -m exo_gym experiment configs/stiffness_study.yaml --out "$2/stiff" > /dev/null
   "$py" -m exo_gym experiment configs/recovery_whatif.yaml --out "$2/whatif" > /dev/null
   for e in LinkageOpen LinkageClose; do "$py" -m exo_gym evaluate --env exo_gym/$e-v0 --out "$2/$e" --no-progress > /dev/null; done
   "$py" -m exo_gym evaluate --env exo_gym/StepHold-v0 --controller pid --controller cmc --controller none --out "$2/step" --no-progress > /dev/null
   "$py" -m exo_gym evaluate --env exo_gym/OpenCloseJoint-v0 --controller pid --controller cmc --out "$2/ocj" --no-progress > /dev/null)
}
out=$(mktemp -d)
run "$wt" "$out/before"
run "$root" "$out/after"
status=0
for f in $(cd "$out/before" && find . -name "*.csv" | sort); do
  if cmp -s "$out/before/$f" "$out/after/$f"; then echo "identical  $f"; else echo "DIFFERENT  $f"; status=1; fi
done
"$py" "$root/tests/tools/step_speed.py" "$wt" "$root"
exit $status
