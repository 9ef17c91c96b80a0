"""Editing the multiplied polynomials of a serialized certificate tree, for tests that forge certificates."""
from __future__ import annotations


def bump_multiplied(expr: dict, old: dict, delta: float) -> int:
    """Add ``delta`` to the first coefficient of every polynomial equal to ``old`` (a serialized polynomial; rows
    compared on its first ``old["nvars"]`` exponents, so a polynomial embedded in more variables matches) that
    the tree ``expr`` multiplies: ``mul`` nodes and members of ``gram_times`` families. Returns how many."""
    n, count, stack = old["nvars"], 0, [expr]
    while stack:
        node = stack.pop()
        stack += node.get("terms", []) + ([node["term"]] if "term" in node else [])
        if node["op"] == "mul":
            if [row[:n] for row in node["poly"]["exponents"]] == old["exponents"] and (
                    node["poly"]["coefficients"] == old["coefficients"]):
                node["poly"]["coefficients"][0] += delta
                count += 1
        elif node["op"] == "gram_times":
            batch = node["polys"]
            offsets = batch["offsets"]
            for lo, hi in zip(offsets[:-1], offsets[1:]):
                rows = [batch["monomials"][t][:n] for t in batch["index"][lo:hi]]
                if rows == old["exponents"] and batch["coefficients"][lo:hi] == old["coefficients"]:
                    batch["coefficients"][lo] += delta
                    count += 1
    return count
