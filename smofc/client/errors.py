"""The client's errors: one root class, each naming the call that failed.

Catch :class:`ClientError` for every failure of the client; the subclasses say which
kind it was, and the message names what was asked (``inject('abrupt', node=2): ...``).
"""

from __future__ import annotations


class ClientError(Exception):
    """Root of every error the client raises."""


class NoAnswer(ClientError):
    """Nothing answered: no drive or controller of that node heard on the bus."""


class Refused(ClientError):
    """The node heard the request and refused it (its counters say so)."""


class ClientTimeout(ClientError, TimeoutError):
    """What was waited for did not happen in time."""


class BadParameter(ClientError, ValueError):
    """A request refused before anything was sent: a bad value, an unknown kind, an
    ambiguous node."""


class BusFailed(ClientError):
    """The bus itself failed under the client (the interface went away)."""
