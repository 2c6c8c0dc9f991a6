"""Evaluation: per-episode records (``records``), metrics over them (``metrics``), reports (``report``)."""
