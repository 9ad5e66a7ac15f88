"""One process-wide lock around IPOPT solves and CasADi solver construction.

CasADi releases the GIL while a solver runs, and IPOPT with its default linear solver MUMPS is
not thread-safe (coin-or/Ipopt#733); building solvers (nlpsol) on two threads at once crashed
too. Trajectory optimisations, MPC construction and MPC fallbacks running on several threads
(the eval's episodes in flight, the deployment's fast and slow loops) take turns through this
lock. Solves of the thread-safe solvers (sqpmethod + qrqp, the generated C solver) do not
take it.
"""

from __future__ import annotations

import threading

IPOPT_LOCK = threading.RLock()
"""Held for every IPOPT solve and every CasADi solver construction in the process."""
