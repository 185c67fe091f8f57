"""Many setups' step pilots in lockstep: each rung of every ladder in one batched solve.

A setup's step pilot (engine/_accuracy.py) is a short sequence of small solves (four seeds
at one step each), whose next step depends on the last result. Run one setup after another,
a study of S setups pays S times a loop of tens of thousands of steps over four seeds, which
is almost all per-step overhead. Run in lockstep, the S pilots' solves of one round go out as
one call over S x 4 lanes (:func:`solve_together`), and the overhead is paid once a round.

Each pilot keeps its own sequential logic: it runs in a thread of its own, and its solves
wait at a barrier until every live pilot has asked for one (or finished); the last to arrive
runs them all. JAX releases the interpreter lock while it computes, and only the thread at
the barrier computes, so the threads add no contention.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor


class Lockstep:
    """A barrier that batches the solves of ``n`` threads: each round, the thread that
    completes it runs ``solve_all`` on every request at once.

    Example:
        >>> from concurrent.futures import ThreadPoolExecutor
        >>> rounds = []
        >>> def solve_all(reqs):
        ...     rounds.append(len(reqs))
        ...     return [r * 10 for r in reqs]
        >>> gate = Lockstep(3, solve_all)
        >>> def worker(i):
        ...     try:
        ...         return [gate.solve(i + k) for k in range(i + 1)]  # 1, 2 and 3 solves
        ...     finally:
        ...         gate.finish()
        >>> with ThreadPoolExecutor(3) as ex:
        ...     print(list(ex.map(worker, range(3))))
        [[0], [10, 20], [20, 30, 40]]
        >>> rounds  # three rounds: the threads that are done no longer hold them up
        [3, 2, 1]
    """

    def __init__(self, n: int, solve_all: Callable[[list], list]):
        self._live = n
        self._solve_all = solve_all
        self._pending: dict[int, object] = {}
        self._results: dict[int, object] = {}
        self._cv = threading.Condition()

    def solve(self, request):
        """This thread's request, solved with those of the round it joins."""
        me = threading.get_ident()
        with self._cv:
            self._pending[me] = request
            self._run_if_complete()
            while me not in self._results:
                self._cv.wait()
            result = self._results.pop(me)
        if isinstance(result, BaseException):
            raise result
        return result

    def finish(self) -> None:
        """This thread asks for nothing more (call it in a ``finally``)."""
        with self._cv:
            self._live -= 1
            self._run_if_complete()

    def _run_if_complete(self) -> None:
        if not self._pending or len(self._pending) < self._live:
            return
        who, reqs = zip(*self._pending.items(), strict=True)
        self._pending = {}
        try:
            outs = self._solve_all(list(reqs))
        except BaseException as exc:  # every thread of the round sees the failure
            outs = [exc] * len(reqs)
        self._results.update(zip(who, outs, strict=True))
        self._cv.notify_all()


def in_lockstep(tasks: Sequence[Callable], solve_all: Callable[[list], list]) -> list:
    """Run ``tasks`` (each ``task(solve)``) in threads of their own, their ``solve(request)``
    calls batched round by round through ``solve_all``; their results in order. One task
    runs on the calling thread, its requests one at a time.

    Example:
        >>> def task(k):
        ...     return lambda solve: solve(k) + solve(k + 1)
        >>> in_lockstep([task(1), task(5)], lambda reqs: [r * r for r in reqs])
        [5, 61]
    """
    if len(tasks) == 1:
        return [tasks[0](lambda req: solve_all([req])[0])]
    gate = Lockstep(len(tasks), solve_all)

    def run(task):
        try:
            return task(gate.solve)
        finally:
            gate.finish()

    with ThreadPoolExecutor(max_workers=len(tasks)) as pool:
        return list(pool.map(run, tasks))
