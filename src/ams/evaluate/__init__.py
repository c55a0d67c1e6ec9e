"""Evaluation: the paper's metrics, evaluation runs, Table I, plots and reports."""
