"""The generic protocol (ocon_env.protocol) is the paper's: on Bennett it agrees with the closed-form scorer."""

import numpy as np
import pytest

from ocon_env import mechanisms, scoring
from ocon_env.protocol import INFEASIBLE_FIT, Protocol

C99 = 3.7  # any positive divisor: both scorers divide by the same number

# Both paths compute the same joint-3 point from the same sin/cos (closed form vs a 4-link D-H product of
# O(1) factors): they differ by round-off, about 1e-15 per coordinate; 1e-12 leaves 1000x room and fails
# on any real difference (another point, frame or angle moves a coordinate by O(0.1)).
AGREE = 1e-12


def test_bennett_features_match_the_closed_form_scorer():
    x = mechanisms.get("bennett").sample(0, 50)
    a12n = x[:, 0] / (1.0 - x[:, 0]) / C99
    want = scoring.features(a12n, x[:, 1], C99)
    got = Protocol("bennett", C99).features(x)
    assert np.abs(got - want).max() < AGREE


def test_bennett_fit_matches_and_infeasible_rows_score_the_constant():
    rng = np.random.default_rng(1)
    x = mechanisms.get("bennett").sample(rng, 20)
    targets = rng.normal(size=(20, 3, 3))
    a12n = x[:, 0] / (1.0 - x[:, 0]) / C99
    want, _ = scoring.waypoint_fit(a12n, x[:, 1], targets, C99)
    proto = Protocol("bennett", C99)
    got, ok = proto.waypoint_fit(x, targets)
    assert ok.all() and np.abs(got - want).max() < AGREE
    x_bad = np.array([[0.1, np.pi / 2]])  # sin(alpha23) = 9: infeasible
    assert not mechanisms.get("bennett").feasible(x_bad)[0]
    fit, ok = proto.waypoint_fit(np.concatenate([x[:1], x_bad]), targets[:2])
    assert ok.tolist() == [True, False] and fit[1] == INFEASIBLE_FIT and np.isfinite(fit[0])


@pytest.mark.parametrize("name", mechanisms.names())
def test_true_shape_fits_its_own_features_exactly(name):
    m = mechanisms.get(name)
    x = m.sample(2, 30)
    proto = Protocol(name, 2.0)
    feats = proto.features(x)
    fit, ok = proto.waypoint_fit(x, feats[..., :3])
    # positions are recomputed from the same inputs: equal to the bit, so the fit is 0 exactly
    assert ok.all() and fit.max() == 0.0
    assert feats.shape == (30, 3, 7) and np.isfinite(feats).all()


def test_goldberg_tracked_point_sees_every_shape_angle():
    proto = Protocol("goldberg5r")
    x = mechanisms.get("goldberg5r").sample(3, 20)
    base = proto.features(x)
    for j in range(3):
        moved = x.copy()
        moved[:, j] += 1e-3
        keep = mechanisms.get("goldberg5r").feasible(moved)
        # a 1e-3 change of one angle moves the features by O(1e-3) (rates are O(1) on the sampled box);
        # 1e-6 is far above round-off (1e-15) and far below the effect
        assert (np.abs(proto.features(moved[keep]) - base[keep]).max(axis=(1, 2)) > 1e-6).all()


def test_bad_c99_is_refused():
    with pytest.raises(ValueError, match="c99"):
        Protocol("goldberg5r", 0.0)
