"""Exceptions raised by halfcar_gym. Every failure is a :class:`HalfCarError` subclass."""

from __future__ import annotations


class HalfCarError(Exception):
    """Base class of every halfcar_gym error."""


class ServerNotFoundError(HalfCarError):
    """No live ``halfcar-env serve --name NAME`` server offers the control service."""


class ServerGoneError(HalfCarError):
    """The server died or stopped serving while the client used it."""


class ServerBusyError(HalfCarError):
    """The server hosts its maximum number of sessions."""


class HalfCarTimeoutError(HalfCarError, TimeoutError):
    """A call to the server did not complete before its deadline."""


class VersionMismatchError(HalfCarError):
    """The client and the server speak different protocol versions."""


class ConfigError(HalfCarError, ValueError):
    """The env config was rejected (the message names the key, the value and the range)."""


class InvalidActionError(HalfCarError, ValueError):
    """An action of the wrong shape, or a NaN/infinite action."""


class ActionDtypeError(HalfCarError, TypeError):
    """An action array of a non-floating dtype."""


class BinaryNotFoundError(HalfCarError, FileNotFoundError):
    """The ``halfcar-env`` executable needed for an embedded server was not found."""


class ProtocolError(HalfCarError):
    """The server answered something the protocol does not allow (or an internal failure)."""
