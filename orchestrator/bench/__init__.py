"""``nmtf bench``: the NMTF controller against the true optimum and the planners users pick today.

- ``cases``: the cases (scenarios, ``NAME@LAM``, sweep points), rows, results and the metrics of a record;
- ``run``: one case: NMTF and NMTF+ in process, the optima, the planners tracked by computed torque;
- ``optimum``: the coupled three-joint time-fuel and minimum-time optima (CasADi + IPOPT, extra ``optimal``);
- ``planners``: global-bound synchronised trapezoid, TOPP-RA (exact torque), Ruckig (extra ``peers``);
- ``tracking``: computed-torque tracking of a planned reference on our plant at the controller's sample period;
- ``nmtf_plus``: NMTF+'s rows and the random-move study;
- ``timing``: per-sample online cost (the controller FMU through fmpy, in process, the baselines);
- ``machine``, ``markdown``, ``report``: what it ran on, the Markdown, and ``nmtf bench`` itself (report.md,
  report.json and the generated region of docs/benchmarks.md).

A benchmark measures and reports; nothing in it passes or fails. (``puma_plant.rebound`` evaluates the plant's
dynamics on CasADi symbols and numpy arrays for the optimum and the planners.)
"""

DEFAULT_CASES = ("case-i", "case-ii", "case-iii", "case-ii-full-load", "case-ii-unknown-load", "case-ii@100000")
DEFAULT_GRID = 100  # N of the optimum's coarse grid; the fine grid is 2 N
