"""Running a benchmark's cases in worker processes, results in case order, and the
``--only key=value`` filter that picks them."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

Task = TypeVar("Task")


def run_tasks(tasks: Sequence[Task], run_task: Callable[[Task], dict[str, Any]],
              init: Callable[..., None], init_args: tuple[Any, ...], jobs: int,
              preload: Sequence[str],
              progress: Callable[[int, dict[str, Any]], None] | None = None
              ) -> list[dict[str, Any]]:
    """Every task's result, in task order; ``jobs`` > 1 runs them in worker processes.

    ``init(*init_args)`` prepares each worker (or this process, for one job);
    ``run_task`` and ``init`` must be module-level functions. With the
    forkserver start method, the workers fork from one server that imported
    ``preload`` once: a run uses one version of the code even while its files
    are being edited.
    """
    results: list[dict[str, Any]] = []
    if jobs <= 1:
        init(*init_args)
        for task in tasks:
            results.append(run_task(task))
            if progress:
                progress(len(results), results[-1])
        return results
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
    if context.get_start_method() == "forkserver":
        context.set_forkserver_preload(list(preload))
    with context.Pool(jobs, initializer=init, initargs=init_args) as pool:
        for result in pool.imap(run_task, tasks, chunksize=1):
            results.append(result)
            if progress:
                progress(len(results), result)
    return results


def parse_only(items: Sequence[str]) -> dict[str, set[str]]:
    """``--only key=value`` items as key -> values (the same key ORs, different keys AND)."""
    only: dict[str, set[str]] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--only wants key=value, got {item!r}")
        only.setdefault(key, set()).add(value)
    return only
