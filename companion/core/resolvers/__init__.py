"""Resolvers behind one interface: ``cone`` (the default), ``paper`` and ``none``."""

from companion.core.resolvers.base import (Decision, NoneResolver, OwnshipKinematics, Resolver, ResolverParams,
                                           RouteTarget, Traffic)
from companion.core.resolvers.cone import ConeResolver
from companion.core.resolvers.paper import PaperResolver

RESOLVERS = {"cone": ConeResolver, "paper": PaperResolver, "none": NoneResolver}


def make_resolver(name: str, params: ResolverParams) -> Resolver:
    try:
        return RESOLVERS[name](params)
    except KeyError:
        raise ValueError(f"unknown resolver {name!r} (known: {', '.join(RESOLVERS)})") from None


__all__ = ["ConeResolver", "Decision", "NoneResolver", "OwnshipKinematics", "PaperResolver", "Resolver",
           "ResolverParams", "RouteTarget", "Traffic", "RESOLVERS", "make_resolver"]
