"""Many sessions and many predictions as Dask tasks: the flight-test campaign and Monte-Carlo
flutter clearance.

* :mod:`flutterwatch.campaign.cluster` opens the Dask client (a ``LocalCluster`` on 127.0.0.1,
  or an existing scheduler);
* :mod:`flutterwatch.campaign.sessions` is the per-session task:
  ``flutterwatch.replay.run.main`` (the replay's pipeline, unchanged) on one session file;
* :mod:`flutterwatch.campaign.merge` merges the sessions' results into the campaign document
  (``campaign.json``), :mod:`flutterwatch.campaign.plot` draws ``campaign.png``,
  :mod:`flutterwatch.campaign.overlay` writes the rerun recording; :mod:`flutterwatch.campaign.run`
  is ``flutterwatch campaign``;
* :mod:`flutterwatch.campaign.montecarlo` samples model parameters (pure numpy) and runs the predictor on a
  sample; :mod:`flutterwatch.campaign.mc_run` distributes the samples and reports the distribution
  (``flutterwatch predict --monte-carlo``).

Layering: campaign imports predictor, service and replay; nothing imports campaign but the CLI.
"""
