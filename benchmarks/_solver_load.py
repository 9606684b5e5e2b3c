"""How hard the constraint solver worked: MuJoCo Warp's per-world constraint rows and solver iterations, sampled
after every timed step as device copies (no host synchronisation), summarised after the timing.

Two workloads of the same humanoid can differ tenfold in contact work: a humanoid standing on its box feet has
about 64 constraint rows, one hovering over the floor none. Benchmarks that compare step rates record both
numbers so that a comparison of unlike workloads shows. MuJoCo Warp's solver loops until every world of the
batch has converged, so on a GPU a solver step costs about the iterations of the slowest world.
"""

from __future__ import annotations


class SolverLoad:
    """Samples of ``solver.mjw_data.nefc`` and ``solver_niter`` ((worlds,) int32 each, of the last solver step
    before a sample) for up to ``steps`` samples.

    Args:
        solver: a ``newton.solvers.SolverMuJoCo``.
        steps: the most samples that will be taken.
    """

    def __init__(self, solver, steps: int):
        import torch
        import warp as wp

        data = solver.mjw_data
        self._rows, self._iterations = wp.to_torch(data.nefc), wp.to_torch(data.solver_niter)
        shape = (max(1, int(steps)), self._rows.shape[0])
        self._rows_log = torch.zeros(shape, dtype=torch.int32, device=self._rows.device)
        self._iterations_log = torch.zeros(shape, dtype=torch.int32, device=self._rows.device)
        self._count = 0

    def sample(self) -> None:
        """Record the current values (two device copies)."""
        if self._count < self._rows_log.shape[0]:
            self._rows_log[self._count] = self._rows
            self._iterations_log[self._count] = self._iterations
            self._count += 1

    def summary(self) -> dict:
        """``constraint_rows_mean`` (per world and sample), ``constraint_rows_max_per_step`` (the largest world's,
        averaged over samples), ``solver_iterations_mean`` and ``solver_iterations_max_per_step`` (likewise);
        ``samples``. Empty without samples."""
        if self._count == 0:
            return {}
        rows = self._rows_log[: self._count].float()
        its = self._iterations_log[: self._count].float()
        return {"samples": self._count,
                "constraint_rows_mean": float(rows.mean()),
                "constraint_rows_max_per_step": float(rows.max(dim=1).values.mean()),
                "solver_iterations_mean": float(its.mean()),
                "solver_iterations_max_per_step": float(its.max(dim=1).values.mean())}
