"""The condenser interface: what the controllers, the QP back ends and the generator read.

Every condenser (:class:`rtmhempc.condense.Condenser`, :class:`rtmhempc.stages.StageCondenser`)
and every wrapper of one (the worst-case, softened and Huber condensers) derives from
:class:`CondenserBase`, so a caller reads each attribute below directly; the defaults are
those of a plain condenser, and a wrapper overrides what its QP family changes. A wrapper
keeps the condenser it extends as ``base`` and reads the base's layout through
:func:`from_base` (properties, not copies, so a bound changed on the base is seen).
"""
from __future__ import annotations

from operator import attrgetter
from types import MappingProxyType


class CondenserBase:
    """Defaults of the condenser interface.

    Attributes
    ----------
    base : CondenserBase
        The plain condenser that fixes ``z``'s layout (weights, box rows, ``zscale``);
        the condenser itself unless it wraps one.
    structured : bool
        True for the structured path (a multistage QP, the states kept).
    osqp_defaults : Mapping
        OSQP settings this QP family needs over ``qp.OSQP_DEFAULTS`` (none).
    step_faults : tuple of str
        Faults of the last ``build``.
    slack_columns, soft_rows, soft_fixed_start, unconstrained : callable or None
        The softened and Huber QPs' hooks (see :mod:`rtmhempc.soft`, :mod:`rtmhempc.huber`);
        None where the QP has none.
    """

    structured = False
    osqp_defaults = MappingProxyType({})
    step_faults = ()
    slack_columns = None
    soft_rows = None
    soft_fixed_start = None
    unconstrained = None

    @property
    def base(self):
        return vars(self).get("_base", self)

    @base.setter
    def base(self, cond):
        self._base = cond

    @property
    def wraps(self):
        """Whether this condenser wraps another one (``base is not self``)."""
        return self.base is not self

    def hard_size(self, qp):
        """``(variables, rows)`` of the hard QP at the start of ``qp`` (all of it here; a wrapper
        that appends variables and rows returns its base's)."""
        return len(qp.g), len(qp.l)

    def reset_state(self):
        """Forget the state kept between builds (none here): a restarted run is fresh."""

    def dual_guess(self, qp):
        """A dual warm start for ``qp``'s rows, or None (none here)."""
        return None


def forward(to, *names):
    """Class decorator: a read-only property ``name`` reading ``self.<to>.name`` per name
    (``to`` may be dotted: ``"wc.base"``)."""
    def decorate(cls):
        for name in names:
            setattr(cls, name, property(attrgetter(f"{to}.{name}"), doc=f"``{to}.{name}``"))
        return cls
    return decorate


def from_base(*names):
    """Class decorator: a read-only property ``name`` reading ``self.base.name`` per name."""
    return forward("base", *names)
