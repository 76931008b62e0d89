"""kappa2 (issue 6): cylinder partition, terminal ingredients, certificates (small eMPC horizons)."""
import copy
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import cylinder_geometry, kappa2_orbit_data

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from design.kappa2 import cylinder as cyl  # noqa: E402
from design.kappa2.stage import Kappa2Tuning, design_kappa2, upstream_inputs  # noqa: E402
from design.kappa2.certificate import CertifiedTerminal, Locator, kappa2_certificate  # noqa: E402
from design.kappa2.cost import bound_quadratics, decrease_quadratics, q_tilde  # noqa: E402
from design.kappa2.regions import RegionSet  # noqa: E402
from design.geometry.quadratic_min import min_over_regions_2d, min_quadratic_on_polytope  # noqa: E402
from design.geometry.polygons import polygon_hrep, polygon_vertices, regular_polygon  # noqa: E402
from design.kappa2.controllable_sets import controllable_sets_2d  # noqa: E402
from design.orbit.orbit_model import f_e5  # noqa: E402

N_SMALL = 5
SAMPLES = 100_000


@pytest.fixture(scope="module")
def orbit(appendix_b_orbit):
    return appendix_b_orbit


@pytest.fixture(scope="module")
def tuning(appendix_b_tuning):
    return appendix_b_tuning


def _design(orbit, t, interpretation="adopted", horizon=N_SMALL, sides=None, samples=SAMPLES, certify=True):
    tu = Kappa2Tuning.from_case(t, interpretation=interpretation, empc_horizon=horizon,
                                polygon_sides=sides or t.polygon_sides)
    return design_kappa2(kappa2_orbit_data(orbit), tu, n_samples=samples, certify=certify)


@pytest.fixture(scope="module")
def small(orbit, tuning):
    return _design(orbit, tuning)


# ------------------------------------------------------------------------------ cylinder
@pytest.mark.parametrize("interpretation", ["adopted", "thesis_literal"])
def test_cylinder_ipopt_agrees_with_sweep(orbit, interpretation):
    g = cylinder_geometry(orbit, interpretation)
    ip, sw = cyl.solve_ipopt(g), cyl.solve_sweep(g)
    for k in ("u3_max", "r_empc"):
        assert abs(ip[k] - sw[k]) <= 1e-6 * abs(sw[k])
    res = cyl.max_volume_cylinder(g)
    assert res["min_slack"] >= -1e-12
    # the sweep's optimum is a maximum of the concave log-volume: neighbours are worse
    u = res["u3_max"]
    for du in (-1e-4, 1e-4):
        r = cyl.radius_for(g, u * (1 + du))
        assert cyl.log_volume(r, u * (1 + du)) < res["log_volume"]


def test_fblin_disk_bound(orbit):
    """(5.53): |f(e5)| <= (|e5| + 2 omega0)|e5| r <= rho(u3_max) on X_t,2, tight at +e5_max."""
    g = cylinder_geometry(orbit, "adopted")
    u3 = 0.07
    e5m = g.e5_max(u3)
    assert e5m == pytest.approx(g.delta * u3 / g.k_w)
    e5 = np.linspace(-e5m, e5m, 20001)
    f = np.abs(f_e5(e5, g.omega0, g.radius))
    assert np.all(f <= (np.abs(e5) + 2 * g.omega0) * np.abs(e5) * g.radius + 1e-15)
    assert f.max() <= g.rho(u3) * (1 + 1e-12)
    assert f.max() == pytest.approx(g.rho(u3), rel=1e-12)


def test_cylinder_plus_fblin_inside_input_set(orbit):
    """Cylinder (+) U_fblin lies in U_bar = M.U: all extreme combinations satisfy the facets."""
    g = cylinder_geometry(orbit, "adopted")
    res = cyl.max_volume_cylinder(g)
    r, u, rho = res["r_empc"], res["u3_max"], res["rho_fblin"]
    th = np.linspace(0, 2 * np.pi, 721)
    circ = np.column_stack([np.cos(th), np.sin(th)])
    pts = []
    for s3 in (-u, u):
        for c in circ[::8]:
            for d in circ[::8]:
                pts.append([r * c[0] + rho * d[0], r * c[1] + rho * d[1], s3])
    pts = np.array(pts)
    assert np.max(pts @ g.A.T - g.b) <= 1e-12


def test_regular_polygon():
    A, b, V = regular_polygon(4, 2.0)
    assert np.allclose(np.abs(A).sum(axis=1), 1.0) and np.allclose(b, 2.0 / np.sqrt(2))
    for n in (3, 4, 6, 7):
        A, b, V = regular_polygon(n, 1.5)
        assert np.allclose(np.linalg.norm(V, axis=1), 1.5)
        assert np.max(V @ A.T - b) <= 1e-12           # vertices on the polygon
        assert np.sum(np.abs(V @ A.T - b) < 1e-12) == 2 * n


# ------------------------------------------------------------------------------ exact minima
def test_exact_min_of_quadratic_on_polygons():
    """The vectorised 2-D minimiser equals the generic face enumeration and is below dense samples."""
    rng = np.random.default_rng(3)
    regs = []
    for _ in range(25):
        pts = rng.normal(size=(7, 2))
        from scipy.spatial import ConvexHull
        h = ConvexHull(pts)
        A, b = h.equations[:, :2], -h.equations[:, 2]
        nrm = np.linalg.norm(A, axis=1)
        regs.append({"A": A / nrm[:, None], "b": b / nrm, "F": [[0.0, 0.0]], "g": [0.0],
                     "H": np.zeros((2, 2)), "f": [0.0, 0.0], "c": 0.0})
    rs = RegionSet.from_regions(regs)
    S = rng.normal(size=(25, 2, 2))
    S = S + S.transpose(0, 2, 1)                     # indefinite, definite, whatever
    s, s0 = rng.normal(size=(25, 2)), rng.normal(size=25)
    val, arg = min_over_regions_2d(rs, S, s, s0)
    for i in range(25):
        v2, _ = min_quadratic_on_polytope(S[i], s[i], s0[i], rs.A[i], rs.b[i])
        assert val[i] == pytest.approx(v2, abs=1e-10)
        X = rng.uniform(-3, 3, size=(20000, 2))
        X = X[np.all(X @ rs.A[i].T <= rs.b[i], axis=1)]
        q = np.einsum("ki,ij,kj->k", X, S[i], X) + X @ s[i] + s0[i]
        assert val[i] <= q.min() + 1e-12
        assert np.all(rs.A[i] @ arg[i] <= rs.b[i] + 1e-9)


def test_face_table_matches_single_polytope_minimiser():
    """The vectorised n-D face table (coupled eMPC) agrees with the per-polytope face enumeration."""
    from design.geometry.quadratic_min import min_over_regions, region_geometry
    rng = np.random.default_rng(8)
    regs = []
    for _ in range(12):
        A = np.vstack([np.eye(4), -np.eye(4), rng.normal(size=(4, 4))])
        A /= np.linalg.norm(A, axis=1)[:, None]
        regs.append({"A": A, "b": rng.uniform(0.5, 1.5, 12), "F": np.zeros((2, 4)), "g": np.zeros(2),
                     "H": np.zeros((4, 4)), "f": np.zeros(4), "c": 0.0})
    rs = RegionSet.from_regions(regs)
    geo = region_geometry(rs)
    S = rng.normal(size=(12, 4, 4))
    S = S + S.transpose(0, 2, 1)
    S[:4] = np.einsum("rij,rkj->rik", S[:4], S[:4])          # some convex ones (interior minima)
    s, s0 = rng.normal(size=(12, 4)), rng.normal(size=12)
    val, arg = min_over_regions(rs, S, s, s0, geo)
    for i, g in enumerate(geo):
        v, _ = min_quadratic_on_polytope(S[i], s[i], s0[i], g.A, g.b, g.vertices, g.vertex_rows)
        assert val[i] == pytest.approx(v, abs=1e-10)
        assert float(arg[i] @ S[i] @ arg[i] + s[i] @ arg[i] + s0[i]) == pytest.approx(v, abs=1e-10)


def test_exact_min_in_3d_against_samples():
    rng = np.random.default_rng(5)
    A = np.vstack([np.eye(3), -np.eye(3), rng.normal(size=(4, 3))])
    A /= np.linalg.norm(A, axis=1)[:, None]
    b = np.concatenate([np.ones(6), 0.8 * np.ones(4)])
    for _ in range(5):
        S = rng.normal(size=(3, 3))
        S = S + S.T
        s = rng.normal(size=3)
        v, x = min_quadratic_on_polytope(S, s, 0.0, A, b)
        X = rng.uniform(-1, 1, size=(200000, 3))
        X = X[np.all(X @ A.T <= b, axis=1)]
        q = np.einsum("ki,ij,kj->k", X, S, X) + X @ s
        assert v <= q.min() + 1e-12 and v >= q.min() - 0.05 * (1 + abs(q.min()))


# ------------------------------------------------------------------------------ eMPC + P_bar
def test_edges_2d_as_the_per_facet_loop(small):
    """RegionSet.edges_2d (vectorised) gives the edges of the plain per-facet loop bit for bit."""
    rs = RegionSet.from_regions(small[1].regions)
    P0, P1, reg = rs.edges_2d()
    ref = []
    for i, (A, b) in enumerate(zip(rs.A, rs.b)):
        for k in range(len(b)):
            a, o = A[k], np.delete(np.arange(len(b)), k)
            p, d = a * b[k] / (a @ a), np.array([-a[1], a[0]])
            num, den = b[o] - A[o] @ p, A[o] @ d
            pos, neg = den > 1e-14, den < -1e-14
            hi = np.min(num[pos] / den[pos]) if pos.any() else np.inf
            lo = np.max(num[neg] / den[neg]) if neg.any() else -np.inf
            if not np.any(num[~(pos | neg)] < -1e-10) and hi - lo > 1e-10 and np.isfinite(lo + hi):
                ref.append((p + lo * d, p + hi * d, i))
    assert len(reg) == len(ref) > len(rs)
    assert np.array_equal(P0, [r[0] for r in ref]) and np.array_equal(P1, [r[1] for r in ref])
    assert np.array_equal(reg, [r[2] for r in ref])


def test_feasible_set_equals_union_of_regions(small):
    d, part = small
    prob = part.problem
    hu = prob.input_constraints[1]
    V = controllable_sets_2d(prob.A, prob.B, (-hu[1], hu[0]), *prob.state_constraints,
                             polygon_vertices(*prob.terminal_set), prob.N)[prob.N]
    A, b = polygon_hrep(V)
    rs = RegionSet.from_regions(part.regions)
    P0, P1, _ = rs.edges_2d()
    assert np.max(np.vstack([P0, P1]) @ A.T - b) <= 1e-9
    # area of the union of the regions equals the area of the polygon (no holes)
    def area(P):
        x, y = P[:, 0], P[:, 1]
        return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    total = sum(area(polygon_vertices(Ar, br)) for Ar, br in zip(rs.A, rs.b))
    assert total == pytest.approx(area(V), rel=1e-9)
    pos = A[:, 0] > 1e-12
    assert d["X_t1"]["e1_reach"] == pytest.approx(float(np.min(b[pos] / A[pos, 0])), rel=1e-9)


def test_P_bar_bounds_V_on_every_region_independently(small, orbit, tuning):
    """Independent check of the certified conditions at region vertices and random points."""
    d, part = small
    P = np.asarray(d["P_bar"]["axis_block"])
    rng = np.random.default_rng(11)
    lam = d["P_bar"]["lambda_q"]
    Qs = np.asarray(d["P_bar"]["Q_s"])
    A, B = part.problem.A, part.problem.B
    worst_b, worst_d = np.inf, np.inf
    for reg in part.regions:
        V = polygon_vertices(reg.A, reg.b)
        w = rng.dirichlet(np.ones(len(V)), size=40)
        X = np.vstack([V, w @ V])
        for x in X:
            Vx = reg.value(x)
            mu = reg.u0(x)
            y = A @ x + B @ mu
            bnd = x @ P @ x - Vx
            dec = x @ P @ x - y @ P @ y - x @ Qs @ x - lam * float(mu @ mu)
            worst_b = min(worst_b, bnd / max(Vx, 1e-12))
            worst_d = min(worst_d, dec / max(x @ Qs @ x + lam * float(mu @ mu), 1e-12))
    assert worst_b >= 0.0 and worst_d >= 0.0
    # the thesis' assumption Q_hat_u >= Q~_u (Sec. 5.3.2) fails for Appendix B: m^2 q_u1 = 21.0 > 10
    a = d["assumption_thesis_Q_u"]
    assert not a["holds"] and a["lambda_max_Q_tilde_u12"] == pytest.approx(14.5 ** 2 * 0.1)
    assert lam == pytest.approx(np.linalg.eigvalsh(q_tilde(orbit["M"], tuning.k2_Q_u)[:2, :2]).max())


def test_P_bar_exact_certificate_rejects_halved_matrix(small):
    d, part = small
    rs = RegionSet.from_regions(part.regions)
    P = 0.5 * np.asarray(d["P_bar"]["axis_block"])
    lam, Qs = d["P_bar"]["lambda_q"], np.asarray(d["P_bar"]["Q_s"])
    S, s, s0 = decrease_quadratics(P, rs, part.problem.A, part.problem.B, Qs, lam)
    assert min_over_regions_2d(rs, S, s, s0)[0].min() < 0
    S, s, s0 = bound_quadratics(0.3 * np.asarray(d["P_bar"]["axis_block"]), rs)
    assert min_over_regions_2d(rs, S, s, s0)[0].min() < 0


def test_e5_terms_telescoping(small):
    """T(e5) - T((1 - k_w) e5) = h_bar(e5) exactly, and h_bar >= the e5 part of the stage cost."""
    d, _ = small
    e5t = d["e5_terms"]
    a = np.array(e5t["coefficients"])
    h = np.array(e5t["h_bar"])
    lam = e5t["lambda"]
    e5 = np.linspace(-0.2, 0.2, 401)
    T = lambda z: a[0] * abs(z) + a[1] * z ** 2 + a[2] * z ** 3 + a[3] * z ** 4
    hb = h[0] * np.abs(e5) + h[1] * e5 ** 2 + h[2] * e5 ** 3 + h[3] * e5 ** 4
    assert np.allclose([T(z) - T(lam * z) for z in e5], hb, rtol=1e-12, atol=1e-15)
    assert np.all(hb >= -1e-15)


# ------------------------------------------------------------------------------ certificate
def test_certificate_passes_small_horizon(small):
    d, _ = small
    c = d["certificate"]
    assert c["samples"] >= SAMPLES and c["passed"]
    assert all(v == 0 for v in c["violations"].values())
    assert c["worst_decrease_margin"] >= 0 and c["worst_bound_margin"] >= 0
    assert c["worst_input_margin"] > -1e-9          # the cylinder touches U's facets: tight
    ts = d["terminal_set"]
    assert ts["kind"] == "polytope_interval" and ts["e5_max"] == pytest.approx(d["cylinder"]["u3_max"])


def _recertify(d, part, orbit, tuning, tc=None, ts=None, n=20000):
    up = upstream_inputs(orbit)
    rs = RegionSet.from_regions(part.regions)
    ax = (np.asarray(d["X_t1"]["axis"]["A"]), np.asarray(d["X_t1"]["axis"]["b"]))
    terminal = CertifiedTerminal(tuning.k_w, tc or d["terminal_cost"], ts or d["terminal_set"], "separable",
                                 Locator(rs), ax)
    return kappa2_certificate(up, terminal, tuning.k2_Q_e, tuning.k2_Q_u, n_samples=n, seed=7, raise_on=())


def test_tampered_P_bar_fails(small, orbit, tuning):
    d, part = small
    tc = copy.deepcopy(d["terminal_cost"])
    W = np.asarray(tc["W"], float)
    W[:4, :4] *= 0.5
    tc["W"] = W
    c = _recertify(d, part, orbit, tuning, tc=tc)
    assert c["violations"]["bound"] > 0 or c["violations"]["decrease"] > 0


def test_tampered_e5_max_fails(small, orbit, tuning):
    d, part = small
    ts = dict(d["terminal_set"], e5_max=2 * d["terminal_set"]["e5_max"])
    c = _recertify(d, part, orbit, tuning, ts=ts)
    assert c["violations"]["input"] > 0


def test_untampered_recertification_passes(small, orbit, tuning):
    d, part = small
    c = _recertify(d, part, orbit, tuning)
    assert not any(c["violations"].values())


# ------------------------------------------------------------------------------ thesis_literal
def test_thesis_literal_reproduces_5m_and_fails_inputs(orbit, tuning):
    d, _ = _design(orbit, tuning, "thesis_literal", horizon=3, samples=20000)
    assert d["X_t1"]["e1_reach"] == pytest.approx(5.0, abs=1e-9)       # Sec. 6.1: "over 5 m"
    assert 0.12 < d["X_t2"]["e5_max"] < 0.14                           # Sec. 6.1: +-0.129 rad
    c = d["certificate"]
    assert not c["passed"] and c["violations"]["input"] > 0            # M^-1.U is not U
