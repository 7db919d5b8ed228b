"""The co-design optimiser: BoTorch over the seven design parameters, with baselines.

Layers, each injected into the next:

- ``space``: the design <-> unit-cube map, the slow-arc constraint, a feasible Sobol stream;
- ``objectives``: what is maximised (efficiency, speed, both), failures, Pareto fronts;
- proposers: ``bo`` (BoTorch qLogNEI / qLogNEHVI), ``baselines`` (Sobol random, CMA-ES), built by
  ``methods.make_proposer``;
- ``worker.run_trial``: the picklable function executors run; ``executors`` opens a process pool
  or a Dask cluster behind one ``concurrent.futures`` interface;
- ``engine.run_trials``: the asynchronous loop (pending points, failures, the log);
- ``runlog``: ``trials.jsonl``, appended and fsynced per trial, resumable;
- ``selection``: the best trial (or the knee) and the Pareto front of a log;
- ``report``: ``report.md`` and the figures of a finished study;
- ``study``: a whole run in an output folder (config, resume, best design, report, exports).

Nothing here imports torch, numpy or the simulator at package import time.
"""
