"""The campaigns: many runs of the outer loop, one report each.

- :mod:`rpc.campaigns.pipeline`: one point of a campaign (target -> identification -> iteration
  -> figures of merit), the pipeline every campaign calls (``run_point``, ``outer_loop_figures``);
- :mod:`rpc.campaigns.compare`: ``rpc compare``, the controllers and laws side by side
  (its report: ``_compare_report``);
- :mod:`rpc.campaigns.paper`: ``rpc paper``, the published figures reproduced (``_paper_report``);
- :mod:`rpc.campaigns.study`: ``rpc study``, a grid of points run on Dask, its table, findings
  and report;
- :mod:`rpc.campaigns.schedule`: ``rpc schedule``, a durability test of iterated blocks repeated
  to a distance, its pseudo-damage against the road and the files a lab loads (its report:
  ``_schedule_report``);
- :mod:`rpc.campaigns.frf_quality`: the map study's numbers (FRF quality, the FRF from played
  pairs, ILC contraction, drift).

A campaign may use the lab's files (:mod:`rpc.lab`), the iteration and everything below it; the
command line (:mod:`rpc.cli`) sits above.  Nothing is imported here: ``import rpc.campaigns.X``
loads what ``X`` needs.
"""
