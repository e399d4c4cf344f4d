"""Errors of the policy stage that the CLI turns into one line and exit code 2."""


class PolicyError(RuntimeError):
    """A policy that cannot be built, trained, loaded or run as configured (one line)."""
