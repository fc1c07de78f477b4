"""Static queries: batched one-shot plans from start to goal in a fixed view.

:mod:`jaxplan.query.solve` holds the solvers (the paper's bidirectional RRT or RRT-Connect,
then shortening), written for one query and batched at the edge; :mod:`jaxplan.query.runner`
splits a large batch into chunks run by one compiled program per thread.
"""

from jaxplan.query.runner import LANES, LANES_PAPER, QueryRunner
from jaxplan.query.solve import (
    Lane,
    QueryConfig,
    QueryResult,
    lane_active,
    lane_init,
    lane_step,
    solve,
    solve_batch,
    solve_stream,
)

__all__ = ["LANES", "LANES_PAPER", "Lane", "QueryConfig", "QueryResult", "QueryRunner",
           "lane_active", "lane_init", "lane_step", "solve", "solve_batch", "solve_stream"]
