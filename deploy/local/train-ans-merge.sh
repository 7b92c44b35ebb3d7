#!/usr/bin/env bash
# Makes the ANS-Merge baseline's weights (models/ans-merge.safetensors) from fresh ones with the
# HTP's recipe and budget (train-recipe.sh), on the training plans only. Usage:
# deploy/local/train-ans-merge.sh [RUN_PREFIX [REPLAN]] (default `ans-merge`); the weights end in
# runs/<prefix>-mappo/htp.safetensors.
exec "$(dirname "$0")/train-recipe.sh" ans-merge "$@"
