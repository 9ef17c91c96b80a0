"""Analysis results and the verdict rule shared by all methods.

A verdict of stability ("GAS" or "LAS") is only ever produced by :func:`decide`, and only when the solver
returned a point, the independent certificate check (:mod:`nnsos.sos.certificate`) proved every identity,
and the closed-loop simulation check found no violation. Everything else is ``not_certified`` with a reason.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from nnsos.sos.certificate import CertificateReport
from nnsos.poly.polynomial import Polynomial
from nnsos.sos.solution import SOSSolution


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
    certificates: list = field(default_factory=list)  # (label, SOSProgram, x) behind the verdict; not serialised here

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
        return out


def decide(solution: SOSSolution | None, report: CertificateReport | None, sim_violations: int | None,
           verdict_if_ok: str, extra_reason: str = "") -> tuple[str, str]:
    """The single verdict rule: solver point + sound certificate + clean simulation, else ``not_certified``.

    Returns
    -------
    (verdict, reason)
    """
    if solution is None:
        return "not_certified", extra_reason or "no SDP was solved"
    if not solution.ok:
        return "not_certified", f"solver status {solution.status.value}" + (f": {solution.result.message}" if solution.result.message else "")
    if report is None or not report.sound:
        why = report.reason if report is not None else "certificate not checked"
        return "not_certified", f"certificate check failed: {why}"
    if sim_violations is None:
        return "not_certified", "simulation check not run"
    if sim_violations > 0:
        return "not_certified", f"simulation found {sim_violations} violations of the certified conditions"
    if extra_reason:
        return "not_certified", extra_reason
    return verdict_if_ok, "certificate proven (identity residual covered by PSD margin) and simulation clean"
