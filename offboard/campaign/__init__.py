"""The campaign: the paper's experiments in one resumable folder.

Eight optimisations (efficiency and speed on flat, rough, stairs and ramp), each an ordinary
``offboard.opt.study`` run in ``studies/OBJECTIVE-TERRAIN/``, then the cross-evaluation of every
efficiency-optimised design and the nominal on every terrain, then the paper's table, the
cross-evaluation matrix and heat map, and a pushable design file and printable whegs per design.

- ``config``: ``CampaignConfig`` (the settings), ``campaign.json``, the resume check;
- ``cells``: ``crosseval.jsonl``, the append-only, fsynced log of cross-evaluation cells;
- ``crosseval``: planning the cells, running them on an executor, the matrix;
- ``tables``: the paper-form table (markdown and CSV), the matrix CSVs, ``summary.md``;
- ``heatmap``: the matrix as a figure, marking each terrain's best and its own design;
- ``result``: what a run hands back (each study's outcome, the whole result); ``sessions``: ``sessions.jsonl``;
- ``summary``: ``summary.md``, the campaign explained to a person;
- ``runner``: ``run_campaign``, which does all of it;
- ``synthetic``: a terrain-dependent synthetic evaluator for dry runs and tests.
"""
