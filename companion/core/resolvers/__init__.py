"""Resolvers behind one interface: ``cone`` (the default), ``paper`` and ``none``."""

from companion.core.resolvers.base import (BatchResolver, Decision, Decisions, NoneResolver, OwnshipKinematics,
                                           ResolverParams, RouteTarget, Traffic)
from companion.core.resolvers.cone import ConeResolver
from companion.core.resolvers.paper import PaperResolver

RESOLVERS = {"cone": ConeResolver, "paper": PaperResolver, "none": NoneResolver}


def make_resolver(name: str, params: ResolverParams) -> BatchResolver:
    try:
        return RESOLVERS[name](params)
    except KeyError:
        raise ValueError(f"unknown resolver {name!r} (known: {', '.join(RESOLVERS)})") from None


__all__ = ["BatchResolver", "ConeResolver", "Decision", "Decisions", "NoneResolver", "OwnshipKinematics", "PaperResolver",
           "ResolverParams", "RouteTarget", "Traffic", "RESOLVERS", "make_resolver"]
