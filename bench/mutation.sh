#!/usr/bin/env bash
# Mutation testing of the modules that decide behaviour, with the fast tests that cover them
# (mutmut 3). Not part of CI's default run: it is CPU-heavy (one mutant = one pytest run of the
# tests that reach the mutated function).
#
#   bench/mutation.sh [--python PY] [--jobs N] MODULE...
#   bench/mutation.sh planning estimation measures viewpoints     # the issue-15 set
#   bench/mutation.sh gridmap grid_search ompl_planner trajopt     # planning/ file by file
#                                                                  # (trajopt: ~1400 mutants, CasADi tests: hours)
#   bench/mutation.sh world_model mpc policy                      # (mpc: ~1200 mutants, ~10 s each
#                                                                  #  under load; test_mpc_codegen left
#                                                                  #  out: it compiles C per mutant)
#   bench/mutation.sh policy_wmnav                                # policy/wmnav.py alone (~920 mutants,
#                                                                  #  ~20 min at --jobs 1)
#   bench/mutation.sh policy_frontier policy_goal_memory policy_proposer policy_detect
#                                                                  # the other policy files that decide
#                                                                  #  (~350-440 mutants each, 2-5 min)
#   bench/mutation.sh policy_baselines policy_trajectory_map policy_markers policy_stack policy_runner
#   bench/mutation.sh policy_presets policy_records   # the rest of policy/ (mutants: baselines ~520,
#                                                     #  trajectory_map ~650, markers ~140, stack ~110,
#                                                     #  presets ~90, records ~50, runner ~35; 1-15 min each)
#   bench/mutation.sh --only '*x_reachable_end__*' policy_goal_memory   # one function of a module
#   bench/mutation.sh --jobs 1 --only '*x_time_parametrize__*' --only '*x_rk4_numpy__*' \
#       --only '*ǁTrajectoryǁsample__*' --only '*ǁTrajectoryOptimizerǁ_check__*' \
#       --only '*ǁTrajectoryOptimizerǁ_radii__*' --only '*ǁTrajectoryOptimizerǁintervals_for__*' \
#       --only '*ǁTrajectoryOptimizerǁ__init____*' trajopt    # trajopt's deciding functions, not the NLP build
#   bench/mutation.sh --jobs 1 --only '*x__xdot__*' --only '*x_unicycle_rk4__*' \
#       --only '*ǁTrajectoryOptimizerǁ_initial_guess__*' --only '*ǁTrajectoryOptimizerǁsolve__*' \
#       --only '*ǁTrajectoryOptimizerǁ_nlp__*' trajopt   # the rest of trajopt: the NLP's build and solve
#                                                        #  (810 mutants, ~35 min at --jobs 1 under load)
#   bench/mutation.sh --jobs 1 --only '*MPCControllerǁstep__*' mpc  # only the mutants of matching names
#                                                                  #  (mutmut's names, fnmatch globs; repeatable:
#                                                                  #  a part of a big module, or its survivors)
#   bench/mutation.sh --list                                      # the known modules
#
# Each MODULE runs in its own copy of the worktree under ${TMPDIR:-/tmp}/wmnav-mutation/MODULE
# (the repository is never touched; sim/wmnav_sim and prompts/ (package wmnav_prompts) go to src/ in
# the copy so that mutmut's src layout finds them), under `nice -n 15`, and prints
#   MODULE killed K survived S timeout T no_tests U score P %
# with score = (killed + timeout) / (killed + timeout + survived). The survivors are listed after
# the score (the copy is kept: `mutmut show NAME` inside it gives a survivor's diff).
# Needs: mutmut>=3.8 and the package importable by PY (default python3).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PY=python3
JOBS=2
ONLY=()

# module -> "only_mutate glob|test files"
declare -A MOD=(
  [planning]="src/wmnav_plan/planning/*|tests/test_ompl_planner.py tests/test_trajopt.py tests/test_grid.py"
  [gridmap]="src/wmnav_plan/planning/gridmap.py|tests/test_ompl_planner.py tests/test_grid.py"
  [grid_search]="src/wmnav_plan/planning/grid_search.py|tests/test_ompl_planner.py"
  [ompl_planner]="src/wmnav_plan/planning/ompl_planner.py|tests/test_ompl_planner.py"
  [trajopt]="src/wmnav_plan/planning/trajopt.py|tests/test_trajopt_checks.py tests/test_trajopt.py"
  [estimation]="src/wmnav_plan/estimation/*|tests/test_ekf.py"
  [measures]="src/wmnav_sim/episodes/measures.py|tests/test_measures.py tests/test_viewpoints.py"
  [viewpoints]="src/wmnav_sim/episodes/viewpoints.py|tests/test_viewpoints.py tests/test_measures.py"
  [world_model]="src/wmnav_plan/world_model/*|tests/test_cvm.py tests/test_grid.py tests/test_wmnav_agent.py"
  [policy]="src/wmnav_plan/policy/*|tests/test_proposer.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py tests/test_frontier.py tests/test_goal_memory.py tests/test_detect.py tests/test_trajectory_map.py tests/test_oscillation.py tests/test_outcomes.py tests/test_offline_vlm.py"
  [policy_wmnav]="src/wmnav_plan/policy/wmnav.py|tests/test_wmnav_agent.py tests/test_wmnav_steps.py tests/test_proposer.py tests/test_oscillation.py tests/test_outcomes.py"
  [policy_frontier]="src/wmnav_plan/policy/frontier.py|tests/test_frontier.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py"
  [policy_goal_memory]="src/wmnav_plan/policy/goal_memory.py|tests/test_goal_memory.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py"
  [policy_proposer]="src/wmnav_plan/policy/proposer.py|tests/test_proposer.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py"
  [policy_detect]="src/wmnav_plan/policy/detect.py|tests/test_detect.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py"
  [policy_baselines]="src/wmnav_plan/policy/baselines.py|tests/test_baselines.py tests/test_vlmnav.py"
  [policy_trajectory_map]="src/wmnav_plan/policy/trajectory_map.py|tests/test_trajectory_map.py tests/test_wmnav_steps.py"
  [policy_markers]="src/wmnav_plan/policy/markers.py|tests/test_markers.py tests/test_proposer.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py tests/test_baselines.py"
  [policy_stack]="src/wmnav_plan/policy/stack.py|tests/test_stack_runner.py"
  [policy_runner]="src/wmnav_plan/policy/runner.py|tests/test_stack_runner.py"
  [policy_presets]="src/wmnav_plan/policy/presets.py|tests/test_wmnav_agent.py tests/test_wmnav_steps.py tests/test_baselines.py"
  [policy_records]="src/wmnav_plan/policy/records.py|tests/test_outcomes.py tests/test_wmnav_agent.py tests/test_wmnav_steps.py tests/test_baselines.py"
  [mpc]="src/wmnav_plan/control/mpc.py|tests/test_mpc.py"
  [executor]="src/wmnav_plan/control/executor.py|tests/test_executor.py"
)

while [[ $# -gt 0 ]]; do
  case "$1" in
    --python) PY="$2"; shift 2 ;;
    --jobs) JOBS="$2"; shift 2 ;;
    --only) ONLY+=("$2"); shift 2 ;;
    --list) for k in "${!MOD[@]}"; do echo "$k: ${MOD[$k]}"; done | sort; exit 0 ;;
    -h|--help) sed -n '2,42p' "$0"; exit 0 ;;
    -*) echo "mutation.sh: unknown option $1" >&2; exit 2 ;;
    *) break ;;
  esac
done
[[ $# -gt 0 ]] || { echo "mutation.sh: name at least one module (--list shows them)" >&2; exit 2; }
for m in "$@"; do
  [[ -n "${MOD[$m]:-}" ]] || { echo "mutation.sh: unknown module $m (--list shows them)" >&2; exit 2; }
done
"$PY" -c "import mutmut" 2>/dev/null || { echo "mutation.sh: mutmut is not installed for $PY" >&2; exit 2; }

BASE="${TMPDIR:-/tmp}/wmnav-mutation"
for m in "$@"; do
  IFS='|' read -r glob tests <<< "${MOD[$m]}"
  work="$BASE/$m"
  rm -rf "$work" && mkdir -p "$work"
  # the worktree's files as they are (tracked and new, not ignored), without build output
  (cd "$ROOT" && git ls-files -co --exclude-standard -z) | (cd "$ROOT" && xargs -0 cp --parents -t "$work" 2>/dev/null || true)
  mv "$work/sim/wmnav_sim" "$work/src/wmnav_sim"
  cp -r "$work/prompts" "$work/src/wmnav_prompts"   # prompts/ ships as the package wmnav_prompts
  existing=""
  for t in $tests; do [[ -f "$work/$t" ]] && existing="$existing $t"; done
  [[ -n "$existing" ]] || { echo "mutation.sh: no test file of $m exists" >&2; exit 2; }
  # the copy's own config (pyproject's [tool.mutmut] would win over setup.cfg: keep none there)
  {
    echo "[mutmut]"
    echo "source_paths = src"
    echo "only_mutate = $glob"
    echo "pytest_add_cli_args_test_selection ="
    for t in $existing; do echo "    $t"; done
    echo "pytest_add_cli_args ="
    echo "    -m"
    echo "    not slow"
    echo "    -p"
    echo "    no:cacheprovider"
    # a mutant's CPU limit is 2 x multiplier x (its tests' time + 1 s): mutmut's 15 gave 3 min per
    # endless loop in grid_search; 3 still leaves 6x the tests' time
    echo "timeout_multiplier = 3"
    echo "also_copy ="
    echo "    prompts"
    echo "    bench"
  } > "$work/setup.cfg"
  start=$(date +%s)
  (cd "$work" && nice -n 15 "$PY" -c 'import sys; from mutmut.__main__ import cli; sys.argv[0] = "mutmut"; cli()' \
      run --max-children "$JOBS" ${ONLY[@]+"${ONLY[@]}"} > mutmut-run.log 2>&1) || { echo "$m: mutmut failed, see $work/mutmut-run.log" >&2; tail -20 "$work/mutmut-run.log" >&2; continue; }
  (cd "$work" && "$PY" -c 'import sys; from mutmut.__main__ import cli; sys.argv[0] = "mutmut"; cli()' export-cicd-stats > /dev/null)
  (cd "$work" && "$PY" -c 'import sys; from mutmut.__main__ import cli; sys.argv[0] = "mutmut"; cli()' results > survivors.txt 2>&1 || true)
  "$PY" - "$m" "$work/mutants/mutmut-cicd-stats.json" "$(( $(date +%s) - start ))" <<'EOF'
import json, sys
m, path, secs = sys.argv[1], sys.argv[2], sys.argv[3]
s = json.load(open(path))
k, t, sv = s["killed"], s["timeout"], s["survived"]
score = 100.0 * (k + t) / max(1, k + t + sv)
print(f"{m}: killed {k} survived {sv} timeout {t} no_tests {s['no_tests']} suspicious {s['suspicious']} "
      f"score {score:.1f} % ({secs} s)")
EOF
  grep -E "survived|no tests" "$work/survivors.txt" | sed 's/^/    /' || true
done
