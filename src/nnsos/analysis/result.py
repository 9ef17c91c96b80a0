"""The result of a run: what ``result.json`` reports.

A verdict of stability ("GAS" or "LAS") is only ever set by :func:`nnsos.check.pipeline.conclude`, after the
identities were proven, bound to the loop and the closed loop simulated; everything else is ``not_certified``
with a reason.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from nnsos.poly.polynomial import Polynomial


@dataclass
class AnalysisResult:
    """Everything ``result.json`` reports (see :meth:`to_dict`)."""

    verdict: str
    reason: str
    method: str
    solver: str
    solver_status: str
    checks: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    sdp: dict = field(default_factory=dict)
    lyapunov: Polynomial | None = None
    lyapunov_vars: list[str] = field(default_factory=list)
    region: Polynomial | None = None
    region_level: float | None = None
    region_vars: list[str] = field(default_factory=list)
    lifting: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)
    certificate: dict = field(default_factory=dict)  # label -> serialised certificate (nnsos.check.serialize), if certified
    proofs: list = field(default_factory=list)  # the claim's Proofs (programs and solutions); not serialised

    @property
    def certified(self) -> bool:
        """True for "GAS"/"LAS"."""
        return self.verdict in ("GAS", "LAS")

    def to_dict(self) -> dict:
        """JSON-ready form with the certificate in the problem's original coordinates."""
        out = {"verdict": self.verdict, "reason": self.reason, "method": self.method, "solver": self.solver,
               "solver_status": self.solver_status, "checks": self.checks, "timing": self.timing, "sdp": self.sdp}
        if self.certified and self.lyapunov is not None:
            out["lyapunov"] = self.lyapunov.to_dict(self.lyapunov_vars)
        if self.certified and self.region is not None:
            out["region"] = {**self.region.to_dict(self.region_vars), "level": self.region_level,
                             "set": "{x : p(x) <= level}"}
        if self.lifting:
            out["lifting"] = self.lifting
        out.update(self.extra)
        if self.certified and self.certificate:
            out["certificate"] = self.certificate
        return out
