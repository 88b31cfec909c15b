"""The run layer: the external-control loop.

The backend protocol and registry (:mod:`~icrit.run.backend`), the orchestrator and its
block stepping (:mod:`~icrit.run.orchestrator`, :mod:`~icrit.run.blockstep`), the energy
monitor, progress, checkpoints and the output-folder guard. It writes records through
the :class:`~icrit.run.orchestrator.ResultsStore` protocol and never imports the results layer.
"""
