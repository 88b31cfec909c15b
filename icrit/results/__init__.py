"""The results layer: the results file (``results.h5`` and ``fields.xdmf``), written and read.

:mod:`~icrit.results.files` holds the layout, the writer, the checked reader and the XDMF;
:mod:`~icrit.results.crack_history` takes the crack histories of a run apart (initiation,
runs of propagation, arrests, speeds, K_I).
"""
