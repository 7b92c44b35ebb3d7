#!/usr/bin/env bash
# Remakes the shipped HTP weights (models/htp.safetensors) from fresh ones, on the training plans
# only (never `test/`), in about 46 minutes on 2 cores (train-recipe.sh). Usage:
# deploy/local/train-htp.sh [RUN_PREFIX [REPLAN]] (default `htp`); the weights end in
# runs/<prefix>-mappo/htp.safetensors. The shipped file's MAPPO stage used sample minibatches,
# the default then; decision minibatches (the default now) gave an equally good file from the
# same student (models/README.md, "Decision minibatches"). Add `minibatch_by: sample` under
# `ppo:` in models/htp-finetune.yaml for the old stage.
exec "$(dirname "$0")/train-recipe.sh" htp "$@"
