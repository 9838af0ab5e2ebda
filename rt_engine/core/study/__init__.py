"""Studies: parameter sweeps and Monte-Carlo robustness of a design (pure core).

A study is a base experiment (virtual rig) plus grid and random axes (`spec`); its cases are
deterministic from the spec (`cases`); each runs the compiled whole-run kernel reduced to its
indices, keeping no signals (`kernel`, `run`); `summary` aggregates per group of grid values.
Running many cases in parallel (Dask) and storing them is outside the core: ``rt_engine.studies``.
"""

from rt_engine.core.study.cases import (
    Case,
    group_values,
    iter_cases,
    resolve_case,
    sample_deltas,
    template_values,
)
from rt_engine.core.study.check import check_study
from rt_engine.core.study.run import RESULT_INDEX_KEYS, CaseRunner, run_case
from rt_engine.core.study.spec import (
    GRID_PARAMS,
    INDEX_NAMES,
    MAX_CASES,
    RANDOM_PARAMS,
    StudyError,
    StudySpec,
    parse_study,
)
from rt_engine.core.study.summary import index_stats, summarise

__all__ = ["Case", "CaseRunner", "StudyError", "StudySpec", "parse_study", "resolve_case", "iter_cases",
           "run_case", "check_study", "summarise", "index_stats", "group_values", "sample_deltas",
           "template_values",
           "GRID_PARAMS", "RANDOM_PARAMS", "INDEX_NAMES", "RESULT_INDEX_KEYS", "MAX_CASES"]
