"""Active learning (paper IV-B, IV-C): the next-best-action planner (eq. 6-8, bi-level, the flip
branch), the policies and their learners (the ensemble, ActiveNeRF, FisherRF) and the loop that
runs them on the workcell."""
