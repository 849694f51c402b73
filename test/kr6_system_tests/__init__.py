"""Helpers for the kr6 system tests: private DDS domains, node processes, bounded waits."""
