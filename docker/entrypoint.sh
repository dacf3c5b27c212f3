#!/bin/sh
# Warm Numba's cache on this machine's CPU (once per container; the cache stays in the
# container), then run the command: `hullskel serve` by default, or `dask scheduler|worker`.
set -eu

case "${HULLSKEL_WARM_UP:-true}" in
  0 | false | False | FALSE | no | off) ;;
  *)
    case "${1:-} ${2:-}" in
      "dask scheduler"*) ;;  # schedules, never runs a job
      hullskel* | dask*)
        python -c "import os; from worker.pool import warm_up; warm_up(os.environ.get('HULLSKEL_JOB_FN', 'worker.pipeline:run_job'))" \
          || echo "hullskel-entrypoint: warm-up failed; kernels compile on the first job" >&2
        ;;
    esac
    ;;
esac

exec "$@"
