"""The study code: what ``coopmanip reproduce``, ``evaluate`` and ``compare`` run.

- ``policies``: every policy by name (the controllers' registry plus ``zero`` and ``rl``) and how
  each runs;
- ``stats``: the statistics over seeds every table uses (one ``ddof``);
- ``reproduce``: the paper's study (Tables I-II, Fig. 2) and the scenario-3 sweep;
- ``evaluate``: policies on scenarios over seeds, records and summaries;
- ``compare``: every policy against every paper scenario, table and plots.
"""
