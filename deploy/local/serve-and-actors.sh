#!/usr/bin/env bash
# One learner and N actors on this machine without containers, each in its own process, logs in
# ./local-run/. Usage: deploy/local/serve-and-actors.sh [ACTORS] (default 2); Ctrl-C stops all.
# `mantm train` does the same with a time budget and a run report; this script leaves the
# learner serving (evaluations, metrics on :9090) until you stop it.
set -euo pipefail
cd "$(dirname "$0")/../.."
actors="${1:-2}"
cargo build --release -p mantm-learner -p mantm-actor
mkdir -p local-run
export MANTM_AUTH_TOKEN="${MANTM_AUTH_TOKEN:-$(head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n')}"
./target/release/mantm serve --checkpoint-dir local-run/checkpoints --run-dir local-run/run >local-run/learner.log 2>&1 &
pids=($!)
trap 'kill -TERM "${pids[@]}" 2>/dev/null; wait' INT TERM EXIT
until ./target/release/mantm health >/dev/null 2>&1; do sleep 1; done
for i in $(seq 1 "$actors"); do
  ./target/release/mantm-actor --learner http://127.0.0.1:50051 --actor-id "local-$i" --envs 1 --agents 2,3,4 --seed "$i" \
    >"local-run/actor-$i.log" 2>&1 &
  pids+=($!)
done
echo "learner on 127.0.0.1:50051 (token in MANTM_AUTH_TOKEN=$MANTM_AUTH_TOKEN), metrics on http://127.0.0.1:9090/metrics, $actors actors; logs in local-run/"
wait
