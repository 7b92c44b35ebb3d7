#!/usr/bin/env bash
# Trains the shipped HTP recipe (models/htp.safetensors) from fresh weights, on the training plans
# only (never `test/`), in about 36 minutes on 2 cores (2,136 s end to end on 2026-12-25;
# train-recipe.sh), with spent goals replanned in every stage's episodes as `mantm eval` does by
# default. Usage: deploy/local/train-htp.sh [RUN_PREFIX [REPLAN]] (defaults `htp` and `spent`);
# the weights end in runs/<prefix>-mappo/htp.safetensors. The shipped file is the `s45` run,
# whose cloning stages were session 41's: a run today trains its own students and lands within
# the recipe's seed spread of it (models/README.md, "The critic reads the unseen area").
exec "$(dirname "$0")/train-recipe.sh" htp "${1:-htp}" "${2:-spent}"
