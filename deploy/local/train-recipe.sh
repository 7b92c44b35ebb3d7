#!/usr/bin/env bash
# The recipe behind the shipped learned planners, from fresh weights on the training plans only
# (never `test/`): behaviour cloning of CoScan with 2 DAgger rounds, one round of DAgger with the
# privileged oracle as teacher, then 107 MAPPO updates of 16 episodes each (models/README.md).
# Usage: deploy/local/train-recipe.sh NETWORK [RUN_PREFIX [REPLAN]]: NETWORK is `htp`
# (train-htp.sh), `ncm` (train-ncm.sh), `ans-merge` (train-ans-merge.sh) or `maans`
# (train-maans.sh), whose network configs are models/NETWORK.yaml; the prefix defaults to
# NETWORK. REPLAN is the replan rule of every stage's episodes (`mantm train --replan`): the
# default `reached` is the rule the three baselines' shipped files were trained under; `spent`,
# the rule `mantm eval` runs by default since 2026-12-21, trains for it and made the shipped HTP
# file (train-htp.sh passes it; models/README.md, "Replanning spent goals").
# The weights end in runs/<prefix>-mappo/htp.safetensors (the run folder's file name for every
# network). A cloning stage whose output exists is not run again; the MAPPO stage resumes from
# its checkpoint.
set -euo pipefail
cd "$(dirname "$0")/../.."
network="${1:?usage: train-recipe.sh htp|ncm|ans-merge|maans [RUN_PREFIX [REPLAN]]}"
prefix="${2:-$network}"
replan=(--replan "${3:-reached}")
case "$network" in
  htp) clone_config=(); finetune=models/htp-finetune.yaml ;;
  ncm | ans-merge | maans) clone_config=(--config "models/$network.yaml"); finetune="models/$network-finetune.yaml" ;;
  *) echo "unknown network \`$network\` (htp, ncm, ans-merge or maans)" >&2; exit 2 ;;
esac
cargo build --release --workspace
mantm=./target/release/mantm
plans=(--maps ../shared/floorplans/train --procedural 8)
clone=(--horizon 0 --agents 2,3,4 --max-updates 0 --eval-episodes 8 --dagger-episodes 64 --dagger-epochs 3 --fresh "${clone_config[@]}" "${replan[@]}")
if [ ! -f "runs/$prefix-coscan/htp-dagger-2.safetensors" ]; then
  "$mantm" train --local --name "$prefix-coscan" "${plans[@]}" "${clone[@]}" \
    --teacher coscan --bc-episodes 96 --bc-epochs 10 --dagger-rounds 2 --seed 81
fi
if [ ! -f "runs/$prefix-oracle/htp-dagger-1.safetensors" ]; then
  "$mantm" train --local --name "$prefix-oracle" "${plans[@]}" "${clone[@]}" \
    --init "runs/$prefix-coscan/htp-dagger-2.safetensors" --teacher oracle --bc-episodes 64 --bc-epochs 3 --dagger-rounds 1 --seed 82
fi
"$mantm" train --local --name "$prefix-mappo" "${plans[@]}" --horizon 300 --agents 3,4 \
  --init "runs/$prefix-oracle/htp-dagger-1.safetensors" --config "$finetune" \
  --episodes-per-update 16 --max-updates 107 --minutes 120 --eval-every 5 --eval-episodes 6 --seed 84 "${replan[@]}"
echo "weights: runs/$prefix-mappo/htp.safetensors"
