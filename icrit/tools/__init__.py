"""The tools: one module per CLI job (run, report, render, sweep, convergence, ballistic,
bench, stress test). Nothing in the library imports them.
"""
