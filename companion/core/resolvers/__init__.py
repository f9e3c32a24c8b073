"""Resolvers behind one interface: ``cone`` (the default), ``paper`` and ``none``."""

from companion.core.resolvers.base import (
    BatchResolver,
    Decision,
    Decisions,
    NoneResolver,
    OwnshipKinematics,
    ResolverParams,
    RouteTarget,
    Traffic,
    agreed_vertical_senses,
)
from companion.core.resolvers.cone import ConeResolver
from companion.core.resolvers.paper import PaperResolver

RESOLVERS = {"cone": ConeResolver, "paper": PaperResolver, "none": NoneResolver}


def make_resolver(name: str, params: ResolverParams, **options) -> BatchResolver:
    """The resolver called ``name``; ``options`` are its design constants (see its class)."""
    if name not in RESOLVERS:
        raise ValueError(f"unknown resolver {name!r} (known: {', '.join(RESOLVERS)})")
    return RESOLVERS[name](params, **options)


__all__ = [
    "RESOLVERS",
    "BatchResolver",
    "ConeResolver",
    "Decision",
    "Decisions",
    "NoneResolver",
    "OwnshipKinematics",
    "PaperResolver",
    "ResolverParams",
    "RouteTarget",
    "Traffic",
    "agreed_vertical_senses",
    "make_resolver",
]
