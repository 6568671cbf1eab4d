"""Plant simulator: the nonlinear octorotor, its faults and gusts, and the simulator processes."""
