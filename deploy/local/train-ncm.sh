#!/usr/bin/env bash
# Makes the NCM baseline's weights (models/ncm.safetensors) from fresh ones with the HTP's recipe
# and budget (train-recipe.sh), on the training plans only. Usage: deploy/local/train-ncm.sh
# [RUN_PREFIX [REPLAN]] (default `ncm`); the weights end in runs/<prefix>-mappo/htp.safetensors.
exec "$(dirname "$0")/train-recipe.sh" ncm "$@"
