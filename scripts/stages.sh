# Stage timing for the test scripts (sourced, not run). `stage NAME` starts a stage: it
# prints `== NAME [clock, +time since the test command started]` and closes the stage
# before it; on exit the script prints each stage's wall time and the total, so that a
# cold run reads as a breakdown. ADP_TEST_START (seconds since the epoch) carries the start
# from ./scripts/test into ./scripts/test-python.

ADP_TEST_START=${ADP_TEST_START:-$(date +%s)}
export ADP_TEST_START
_stages_start=$(date +%s)
_stage_name=""
_stage_start=0
_stage_lines=()

_stage_clock() { printf '%d:%02d' $(($1 / 60)) $(($1 % 60)); }

_stage_close() {
    if [ -n "$_stage_name" ]; then
        _stage_lines+=("$(printf '%8s  %s' "$(_stage_clock $(($1 - _stage_start)))" "$_stage_name")")
    fi
    _stage_name=""
}

stage() {
    local now
    now=$(date +%s)
    _stage_close "$now"
    _stage_name=$1
    _stage_start=$now
    echo "== $1  [$(date +%H:%M:%S), +$(_stage_clock $((now - ADP_TEST_START)))]"
}

# stages_summary TITLE: the table of stage times (installed as the EXIT trap by stages_trap).
stages_summary() {
    local rc=$? now
    now=$(date +%s)
    _stage_close "$now"
    echo "== stage times: $1 ($([ "$rc" = 0 ] && echo passed || echo "failed, exit $rc"))"
    if [ ${#_stage_lines[@]} -gt 0 ]; then
        printf '%s\n' "${_stage_lines[@]}"
    fi
    printf '%8s  %s\n' "$(_stage_clock $((now - _stages_start)))" "total"
    return "$rc"
}

stages_trap() {
    # shellcheck disable=SC2064 # the title is fixed when the trap is set
    trap "stages_summary '$1'" EXIT
}
