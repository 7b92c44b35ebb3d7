#!/usr/bin/env bash
# Makes the MAANS baseline's weights (models/maans.safetensors) from fresh ones with the HTP's
# recipe and budget (train-recipe.sh) on the MAANS network and rewards (models/maans*.yaml).
# deploy/local/train-maans.sh [RUN_PREFIX [REPLAN]] (default `maans`); the weights end in
# runs/<prefix>-mappo/htp.safetensors.
exec "$(dirname "$0")/train-recipe.sh" maans "$@"
