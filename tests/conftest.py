"""Hypothesis runs the same examples on every run and machine (a test's own settings add to
this profile): a failure seen once is seen again, and no run depends on a database left by
an earlier one."""

from hypothesis import settings

settings.register_profile("blindloc", derandomize=True, database=None)
settings.load_profile("blindloc")
