"""The pipeline: library functions that take a typed, frozen config and return (and write)
results, one module per step of the thesis's Chapter 4 (docs/model.md sections 3-5):

* :mod:`~lanegame.pipeline.basis`: Phase 1, a primitive policy per basis road (thesis 4.3,
  Algorithm 2);
* :mod:`~lanegame.pipeline.compose`: Phase 2 on one road (thesis Algorithm 3, section 4.4);
* :mod:`~lanegame.pipeline.evaluate`: drive composites and primitives on the roads (thesis
  4.5, Appendix C);
* :mod:`~lanegame.pipeline.calibrate`: the grid's traffic from a simulator's arrivals;
* :mod:`~lanegame.pipeline.reproduce`: the four steps end to end and their report;
* :mod:`~lanegame.pipeline.demo`: one road driven, Monte Carlo beside the exact model;
* :mod:`~lanegame.pipeline.roads`: the table of roads; :mod:`~lanegame.pipeline.traffic`: the
  traffic mode that drives a road and its rows' label.

The ``lanegame`` command (:mod:`lanegame.cli`) parses options into these configs and calls
these functions; the pipeline never calls the command.
"""
