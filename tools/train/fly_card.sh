#!/usr/bin/env bash
# The navigation tables of the policy card (the paper's Tables III and IV): every planner of
# PLANNERS on the same 50 episodes of validation motion in scenes (the room scans and walls and
# boxes placed around the motion), without noise and at noise level 5, each without and with
# self-occlusion.
#
#   tools/train/fly_card.sh POLICY[,POLICY…] OUT [DATA]   (several policies: one row each)
#   PLANNERS=dc-static,dc-cv,reachable,dc-forecast,scenario,policy EPISODES=50 SEED=1
#   BODY_BUFFER=0.2 (metres the MPC planners keep beyond the 0.5 m collision distance; 0 = SPEC §5)
#   NOISE="0 5" OCCLUSION="no yes" (the tables to run)
#   POLICY_SAMPLES=1 (comma-separated draws per step, one policy row each: 1 is SPEC §4's policy,
#   K > 1 the best of K with its safety layer's fallbacks)
#   POLICY_FALLBACK=mpc (comma-separated fallbacks of the best-of-K rows, one row each: mpc for the
#   DC MPC tried before the brake and escapes, or escape for those alone)
#   POLICY_CHECK=reachable (comma-separated checks of the best-of-K rows, one row each: reachable,
#   the sound check on the person's reachable set, or cv, the person moving on at constant velocity)
#   SPLIT=weights/splits/bandai.json (its validation clips are replayed)
#   IN_THE_WAY=no (yes: only episodes in which the person is in the way, `fly --in-the-way`)
#   WEIGHTS=the motion model the policies read (fly's default --weights when unset)
set -euo pipefail
policy_flags=(); IFS=, read -ra policies <<< "$1"
for p in "${policies[@]}"; do policy_flags+=(--policy "$p"); done
out=$2; data=${3:-../shared/data}
bin=${HUMANFLOW_BIN:-target/release/humanflow}
planners=${PLANNERS:-all}
episodes=${EPISODES:-50}
seed=${SEED:-1}
buffer=${BODY_BUFFER:-0}
policy_samples=${POLICY_SAMPLES:-1}
policy_fallback=${POLICY_FALLBACK:-mpc}
policy_check=${POLICY_CHECK:-reachable}
split=${SPLIT:-weights/splits/bandai.json}
in_the_way=""; [ "${IN_THE_WAY:-no}" = yes ] && in_the_way=--in-the-way
weights=(); [ -n "${WEIGHTS:-}" ] && weights=(--weights "$WEIGHTS")
mkdir -p "$out"
for noise in ${NOISE:-0 5}; do
  for o in ${OCCLUSION:-no yes}; do
    occ=""; [ "$o" = yes ] && occ=--occlusion
    # shellcheck disable=SC2086 # $occ and $in_the_way are empty or one flag
    "$bin" fly --planner "$planners" --episodes "$episodes" --seed "$seed" --noise "$noise" $occ $in_the_way \
      --body-buffer "$buffer" --policy-samples "$policy_samples" --policy-fallback "$policy_fallback" \
      --policy-check "$policy_check" --data "$data" --split "$split" --room "$data/scenes/room_scan1.pcd" --room "$data/scenes/room_scan2.pcd" \
      "${policy_flags[@]}" "${weights[@]}" --draw first,failed -o "$out" | tee -a "$out/tables.log"
  done
done
