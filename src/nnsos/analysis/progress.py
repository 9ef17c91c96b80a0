"""Progress of a search as events: what a long run is doing, with its numbers (the sinks that show them are in
:mod:`nnsos.report.progress`).

Every search receives a :data:`ProgressFn` (or ``None``) and sends :class:`Progress` events through an
:class:`Emitter`, which adds the fields fixed for the whole search (the method) and counts the SDPs solved. The
stages, and the fields their events carry besides those of the emitter:

``method``
    A comparison method starts (``method``, ``comparison``; the main method is in every event's ``method``).
``build``
    An SDP is being built (``sdp``); long builds of large networks show here.
``solve``
    An SDP is built and being solved (``sdp``, ``sdps`` solved before it, and its size: ``psd_blocks``,
    ``largest_block``, ``n_eq``, ``n_vars``).
``try``
    Levels are being tried, one SDP each (``sdps``; Algorithm 1: ``iteration``, ``step`` ``A`` or ``B``,
    ``alphas``; the two-step method's sublevel sets: ``gamma``).
``alpha``
    Algorithm 1 has the answer of one level (``iteration``, ``step``, ``alpha``, ``feasible``, ``sdps``).
``iteration``
    An iteration of Algorithm 1 is finished (``iteration``, ``alpha_A``, ``alpha_B``, ``best_alpha``, ``sdps``,
    ``elapsed_s``, ``note``).
``step``
    A method goes on to its next part (the two-step method's sublevel search: ``sublevel``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

from nnsos.analysis.claim import size_line
from nnsos.sos.program import SOSProgram


@dataclass(frozen=True)
class Progress:
    """One progress event.

    Attributes
    ----------
    stage
        What happened (see the module docstring).
    message
        The event in one line of text.
    fields
        Its numbers: JSON-ready values by name.
    """

    stage: str
    message: str
    fields: Mapping[str, Any] = field(default_factory=dict)

    def __str__(self) -> str:
        return self.message


ProgressFn = Callable[[Progress], None]


class Emitter:
    """Sends the events of one search to a :data:`ProgressFn` (nothing without one).

    Parameters
    ----------
    progress
        The receiver, or ``None``.
    **fields
        Fields of every event (``method=...``).

    Attributes
    ----------
    sdps
        SDPs announced by :meth:`solving` and :meth:`trying` so far (the ``sdps`` field of their events).
    """

    def __init__(self, progress: ProgressFn | None, **fields: Any) -> None:
        self.progress, self.fields = progress, fields
        self.sdps = 0

    def __call__(self, stage: str, message: str, **fields: Any) -> None:
        """Send one event (its fields after the emitter's)."""
        if self.progress is not None:
            self.progress(Progress(stage, message, {**self.fields, **fields}))

    @property
    def prefix(self) -> str:
        """The start of every message: the method."""
        return f"{self.fields.get('method', 'search')}: "

    def building(self, sdp: str) -> None:
        """Building the SDP named ``sdp`` starts: event ``build``."""
        self("build", f"{self.prefix}building the {sdp} SDP", sdp=sdp)

    def solving(self, sdp: str, program: SOSProgram, **fields: Any) -> None:
        """The built SDP named ``sdp`` is about to be solved: event ``solve`` with its size (computed only when
        someone receives it)."""
        if self.progress is not None:
            sizes = program.sizes()
            blocks = sizes["psd_blocks"]
            self("solve", f"{self.prefix}solving the {sdp} SDP ({size_line(sizes)})", sdp=sdp, sdps=self.sdps,
                 psd_blocks=len(blocks), largest_block=max(blocks, default=0), n_eq=sizes["n_eq"],
                 n_vars=sizes["n_vars"], **fields)
        self.sdps += 1

    def trying(self, what: str, **fields: Any) -> None:
        """One SDP of a search over levels is built and solved next: event ``try``."""
        self("try", self.prefix + what, sdps=self.sdps, **fields)
        self.sdps += 1
