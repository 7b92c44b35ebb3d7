#!/usr/bin/env bash
# Remakes the shipped HTP weights (models/htp.safetensors) from fresh ones, on the training plans
# only (never `test/`), in about 53 minutes on 2 cores (train-recipe.sh), with spent goals
# replanned in every stage's episodes as `mantm eval` does by default. Usage:
# deploy/local/train-htp.sh [RUN_PREFIX [REPLAN]] (defaults `htp` and `spent`); the weights end
# in runs/<prefix>-mappo/htp.safetensors. The shipped file is `bash deploy/local/train-htp.sh
# s45` (models/README.md, "The critic reads the unseen area").
exec "$(dirname "$0")/train-recipe.sh" htp "${1:-htp}" "${2:-spent}"
