"""``herdsim bench``, the benchmark harness: any policy, the same scenarios, seeds and metrics, one table.

A grid is policies × tasks × scenarios × swarm sizes × seeds × backends, times the robustness sweeps
(:data:`SWEEPS`: the radio's packet loss, delay and bandwidth, the sensing noise and blind sector, the
fraction of drones failing, and on MuJoCo the wind gusts and the vehicles' spread); each cell runs one
episode of the env core (:class:`~herdsim.envs.core.SingleWorldCore`) under one policy with the batched
policy call shape (scripted and learned alike) and yields one flat row: the swarm metrics at the episode's
end, the settle time, the tracking error, the collisions, the return and the wall time.

    grid = Grid(policies=("shepherding", "ppo"), sizes=(20,), seeds=tuple(range(20)))
    robust = Grid(policies=("shepherding",), losses=(0.0, 0.3), delays=(0.0, 0.1), noises=(0.0, 0.2),
                  failure_fractions=(0.0, 0.1))                                  # degradation curves
    report = run_grid(grid, "results/bench")              # resumable; processes on all cores
    board = leaderboard(report.rows, grid)                # means with 95 % t-intervals over seeds
    print(leaderboard_markdown(board))

Rows are appended to ``results.csv`` (flushed per row) as cells finish; ``results.json`` (the options,
the grid and the rows) is written atomically when the run starts and when it ends (``results.csv`` is
the record of every finished cell). Rerunning the same grid into the same folder skips the cells already
there, so a killed run loses at most the cells in flight. Results made under other episode options are
refused rather than mixed, a damaged result file is reported with its name and line, and a folder without
result rows counts as empty; a ``results.csv`` from before a sweep axis existed is upgraded in place (its
cells had the axis at 0, and keep their keys).

A grid holds at most :data:`MAX_CELLS` cells (checked before anything is expanded or written). Pool
workers ignore Ctrl-C (the parent stops them) and exit on their own when the parent process dies.

Policies by name (:func:`make_policy`): the scripted ``shepherding``, ``olfati``, ``earlier_law``,
``random`` (uniform in the action box), ``idle`` (zero acceleration: the do-nothing floor), the shipped
learned ``ppo``, and ``learned:<path>`` for any actor checkpoint of :mod:`herdsim.controllers.learned`.
"""

