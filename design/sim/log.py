"""log.csv of a closed-loop run: one row per controller sample, floats as ``repr``."""


def _num(v):
    v = float(v)
    if v == 0.0:
        return "0.0"
    return repr(v)


CSV_COLS = (["t", "x1", "y1", "alpha_body", "x2", "y2", "omega", "c1", "c2", "c3", "c4", "alpha",
             "e1", "e2", "e3", "e4", "e5", "chi1", "chi2", "chi1_dot", "chi2_dot", "chi1_ddot", "chi2_ddot",
             "F_x", "F_y", "T", "Fbar_x", "Fbar_y", "Tbar", "Fnom_x", "Fnom_y", "Tnom",
             "Fbody_x", "Fbody_y", "Tbody"])


def log_csv(rows, names):
    head = CSV_COLS + [f"thr_{n}" for n in names] + ["excess", "violation", "iterations", "status"]
    out = [",".join(head)]
    for r in rows:
        vals = [r["t"], *r["x"], *r["c"][:4], r["c"][5], *r["e"][:5], *r["chi"], *r["chid"], *r["chidd"]]
        cells = [_num(v) for v in vals]
        if "F" in r:
            cells += [_num(v) for v in (*r["F"], *r["u_bar"], *r["u_nom"], *r["F_body"], *r["thr"], r["excess"])]
            cells += ["1" if r["violation"] else "0", "" if r["iterations"] is None else str(r["iterations"]),
                      r["status"]]
        else:
            cells += [""] * (len(head) - len(cells))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"
