"""Staged rollouts of settings changes: which installs get the candidate settings (a stable hash), the
pre-registered plan a rollout is judged by, and the statistics that promote, revert or keep
collecting, judged on frame time and battery against a control group.

The core (`assign`, `plan`, `sequential`, `stats`, `evidence`, `evaluate`) is pure: no HTTP, no
database. The service (its store and admin router) and `bench/rollouts.py` call the same functions.
"""
