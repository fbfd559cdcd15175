"""Helpers of the test suite (the only modules tests import from each other)."""
