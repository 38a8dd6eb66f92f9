"""The pipeline: library functions that take a typed, frozen config and return typed, frozen
results, one module per step of the thesis's Chapter 4 (docs/model.md sections 3-5). The
pipeline computes and writes nothing: :mod:`lanegame.evaluation` writes its results into run
directories (:mod:`lanegame.evaluation.runs`, :mod:`lanegame.evaluation.basis_runs`) and
builds the reports.

* :mod:`~lanegame.pipeline.basis`: Phase 1, a primitive policy per basis road (thesis 4.3,
  Algorithm 2);
* :mod:`~lanegame.pipeline.compose`: Phase 2 on one road (thesis Algorithm 3, section 4.4);
* :mod:`~lanegame.pipeline.evaluate`: drive composites and primitives on the roads (thesis
  4.5, Appendix C);
* :mod:`~lanegame.pipeline.calibrate`: the grid's traffic from a simulator's arrivals;
* :mod:`~lanegame.pipeline.reproduce`: the four steps end to end (the report is
  :mod:`lanegame.evaluation.reproduction`'s);
* :mod:`~lanegame.pipeline.demo`: one road driven, Monte Carlo beside the exact model;
* :mod:`~lanegame.pipeline.roads`: the table of roads; :mod:`~lanegame.pipeline.traffic`: the
  traffic mode that drives a road and its rows' label; :mod:`~lanegame.pipeline.results`:
  the typed results of compose, evaluate and reproduce; :mod:`~lanegame.pipeline.budget`:
  a drive's memory and time, estimated before it runs; :mod:`~lanegame.pipeline.front`: the
  exact front of a grid road's off-paved and collision rates (docs/model.md section 5.7);
  :mod:`~lanegame.pipeline.verdicts`: the verdicts of a run (paired comparisons, agreement
  tests, aggregates, rank correlations; docs/model.md section 9), returned in the evaluation's
  result; :mod:`~lanegame.pipeline.roles`: a policy's role from its name.

The ``lanegame`` command (:mod:`lanegame.cli`) parses options into these configs and calls
these functions; the pipeline never calls the command.
"""
