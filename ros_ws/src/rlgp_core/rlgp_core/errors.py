"""Exception tree of R-LGP: every message says what was wrong and what would be valid."""


class RlgpError(Exception):
    """Base class of all errors raised by R-LGP code."""


class ConfigError(RlgpError):
    """A robot, world, task or parameter file (or value) is malformed or inconsistent."""


class QueryError(RlgpError):
    """A request cannot be answered: bad numbers, a point outside the workspace, in an obstacle, or unreachable."""


class ServiceUnavailable(RlgpError):
    """A service the answer depends on is absent, was lost while answering, or did not answer in time: no statement
    about the request itself (unlike QueryError, which says the request has no answer)."""


class Cancelled(RlgpError):
    """The caller stopped the work under way (a cancelled goal, a node shutting down): its partial result means
    nothing, and nothing about the request itself is known."""
