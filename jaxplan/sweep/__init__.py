"""Parameter sweeps: one planner parameter over a grid of values x trials (``jaxplan sweep``).

See :mod:`jaxplan.sweep.core` for how the grid runs and :mod:`jaxplan.sweep.report` for the
table, the plot and the resumable results file; ``docs/vicinity.md`` for the vicinity study.
"""

from jaxplan.planners.params import PARAM_DOMAINS, check_values, param_names
from jaxplan.sweep.core import (
    OBJECTIVE,
    SweepSpec,
    best_value,
    calibrated_spec,
    parse_values,
    records_by_value,
    run_sweep,
    stacked_params,
    summarize,
)

__all__ = ["OBJECTIVE", "PARAM_DOMAINS", "SweepSpec", "best_value", "calibrated_spec",
           "check_values", "param_names",
           "parse_values", "records_by_value", "run_sweep", "stacked_params", "summarize"]
