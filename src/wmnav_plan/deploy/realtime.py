"""The driver and executor the stack uses on a real-time robot (`LinkRobot`).

- `RealtimeDriver`: the lock-step driver, except that the robot's fast loop steps the EKF
  (it runs every tick, also while nobody commands the robot), so a tick only records.
- `RealtimeExecutor`: the optimising executor, except that its look-ahead while driving
  (capture a view, integrate it into the map, check the path) runs in a worker thread: a
  camera round trip and a map update must not delay a control tick. The path is reported
  blocked at the first tick after a look that found it blocked.
"""

from __future__ import annotations

import threading

from wmnav_plan.control.drive import Driver, ExecutionReport
from wmnav_plan.control.executor import OptimisingExecutor
from wmnav_plan.interfaces import StepResult


class RealtimeDriver(Driver):
    def estimate(self, res: StepResult) -> None:
        """Nothing: the robot's fast loop has already stepped the EKF with this tick."""


class RealtimeExecutor(OptimisingExecutor):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._worker: threading.Thread | None = None
        self._blocked: bool | None = None
        self.async_looks = 0

    def _track(self, ref, goal, grid, rep: ExecutionReport) -> str:
        try:
            return super()._track(ref, goal, grid, rep)
        finally:
            self._join()

    def _recheck(self, ref, tau: float, rep: ExecutionReport) -> bool:
        if self._worker is not None and self._worker.is_alive():
            return False
        blocked, self._blocked = bool(self._blocked), None
        if blocked:
            return True

        def look() -> None:
            self._look(rep)
            self._blocked = self._path_blocked(ref, tau)

        self.async_looks += 1
        self._worker = threading.Thread(target=look, name="look-ahead", daemon=True)
        self._worker.start()
        return False

    def _join(self) -> None:
        if self._worker is not None:
            self._worker.join()
            self._worker = None
        self._blocked = None
