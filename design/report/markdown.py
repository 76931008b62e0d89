"""Markdown formatting of the reproduction report: numbers, weights, certificates, tables."""


def fmt(v, digits=4):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v == 0:
            return "0"
        a = abs(v)
        if a >= 1e4 or a < 1e-3:
            return f"{v:.{digits}g}"
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(fmt(x, digits) for x in v) + ")"
    return str(v)


def diag(M):
    """diag(...) of a list-of-lists weight if it is diagonal, else the matrix."""
    try:
        n = len(M)
        if all(M[i][j] == 0 for i in range(n) for j in range(n) if i != j):
            return "diag(" + " ".join(fmt(float(M[i][i])) for i in range(n)) + ")"
    except TypeError:
        pass
    return fmt(M)


def certificate_text(c):
    if not isinstance(c, dict):
        return "—"
    m = [c.get(k) for k in ("worst_input_margin", "worst_invariance_margin", "worst_decrease_margin")]
    ok = c.get("passed")
    if ok is None and all(isinstance(v, (int, float)) for v in m):
        ok = all(v >= 0 for v in m)
    return (f"{'passed' if ok else '**failed**' if ok is not None else '?'}, {c.get('samples')} samples; "
            + " / ".join(fmt(v) for v in m))


def table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        out.append("| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |")
    return out


def lookup(d, *path):
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d
