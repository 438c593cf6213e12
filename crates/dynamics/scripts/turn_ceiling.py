#!/usr/bin/env python3
"""How well can the in-hand turn of a pivoting transition be predicted at all, by which kind of
predictor, and from what? Reference measurements for issue 26 (the world) and issue 28 (the
learned models), made with scikit-learn and the readers of `../shared/tools/dataset_check.py`
(same features, same gradient boosting), so that they share none of our code.

  classes TRAIN.mcap SCORE.mcap...   fit on TRAIN, score on each SCORE file: unrestricted
                                     gradient boosting (with and without 20 principal
                                     components of the pooled maps), a predictor additive in
                                     the action (any function of the state, maps included,
                                     plus a constant gain times the action: what a model
                                     linear in the action can be at best), and least squares
                                     without a bias (the paper's linear baseline on these
                                     features)
  hidden FILE.mcap TEST.mcap         the same gradient boosting, 5-fold on FILE, by step of
                                     the sequence, leave-one-tool-out and FILE -> TEST: with
                                     the check's features, with the true in-hand pose and the
                                     membranes' load on the tool, and with everything the
                                     simulator records of its state (`/ground_truth`)

Set-up: python3 -m venv .venv && .venv/bin/pip install mcap numpy scikit-learn
Run from the repository root (the shared tools lie beside the checkout, in ../shared/tools).
"""
import base64
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', '..', 'shared', 'tools'))
from dataset_check import features, r2, read  # noqa: E402
from sklearn.decomposition import PCA  # noqa: E402
from sklearn.ensemble import HistGradientBoostingRegressor  # noqa: E402
from sklearn.model_selection import KFold  # noqa: E402


def gb():
    return HistGradientBoostingRegressor(max_iter=400, learning_rate=0.05)


def held(path):
    return [(d, g) for d, g in read(path) if g['t']['in_hand'] is not None and g['t1']['in_hand'] is not None]


def pooled(rows):
    maps = [np.concatenate([np.frombuffer(base64.b64decode(d['t'][k]), '<f4') for k in ('pooled_left', 'pooled_right')])
            for d, _ in rows]
    return np.nan_to_num(np.array(maps, float))


# The first columns of `hidden_state`: the true in-hand pose (3) and the membranes' load (3).
POSE_AND_LOAD = 6


def hidden_state(rows):
    out = []
    for _, g in rows:
        t, h = g['t'], g['t']['hidden']
        out.append([*t['in_hand'], *h['membrane_force_g'], *t['grip_n'], *t['env_force_world_n'], float(t['env_contact']),
                    *h['anchor_tool_m'], h['anchor_theta_rad'], *h['grasp_stiffness'], h['env_elastic_m'],
                    *h['wrench_ft_true']])
    return np.array(out, float)


class AdditiveInAction:
    """g(state) + b . action + c, fitted by backfitting: gradient boosting on the state, least
    squares on the action, five rounds."""

    def __init__(self, n_state):
        self.n_state = n_state

    def split(self, X):
        return X[:, :self.n_state], np.c_[X[:, self.n_state:], np.ones(len(X))]

    def fit(self, X, y):
        S, A = self.split(X)
        g = np.zeros(len(y))
        for _ in range(5):
            self.b = np.linalg.lstsq(A, y - g, rcond=None)[0]
            self.g = gb().fit(S, y - A @ self.b)
            g = self.g.predict(S)
        return self

    def predict(self, X):
        S, A = self.split(X)
        return self.g.predict(S) + A @ self.b


def estimated(path):
    """The transitions of `path` whose state has an estimate, their features and true turns."""
    rows = held(path)
    X, y, _, _ = features(rows)
    ok = ~np.isnan(X).any(1)
    return [r for r, k in zip(rows, ok) if k], X[ok], y[ok]


def classes(train, scored):
    rows, X, y = estimated(train)
    n_state = X.shape[1] - 4
    pca = PCA(20, random_state=0).fit(pooled(rows))

    def with_maps(X, rows):
        return np.c_[X[:, :n_state], pca.transform(pooled(rows)), X[:, n_state:]]

    Xm = with_maps(X, rows)
    # (name, fitted predictor, whether it reads the maps)
    fits = [
        ('unrestricted', gb().fit(X, y), False),
        ('unrestricted, maps', gb().fit(Xm, y), True),
        ('additive in the action, maps', AdditiveInAction(n_state + 20).fit(Xm, y), True),
    ]
    lin = np.linalg.lstsq(X, y, rcond=None)[0]
    print(f"fitted on {train}: {len(y)} transitions")
    for path in scored:
        rows2, X2, y2 = estimated(path)
        X2m = with_maps(X2, rows2)
        scores = [f"{name} {r2(y2, m.predict(X2m if maps else X2)):.3f}" for name, m, maps in fits]
        scores.append(f"least squares, no bias {r2(y2, X2 @ lin):.3f}")
        print(f"  {path} ({len(y2)}): R^2 " + ', '.join(scores))


def hidden(path, test):
    rows, rows2 = held(path), held(test)
    X, y, tools, steps = features(rows)
    X2, y2, _, _ = features(rows2)
    H, H2 = hidden_state(rows), hidden_state(rows2)
    sets = {
        "the check's features": (X, X2),
        'and the true pose and the membranes\' load': (np.c_[X, H[:, :POSE_AND_LOAD]], np.c_[X2, H2[:, :POSE_AND_LOAD]]),
        'and everything the simulator records': (np.c_[X, H], np.c_[X2, H2]),
    }
    for name, (F, F2) in sets.items():
        p = np.zeros(len(y))
        for a, b in KFold(5, shuffle=True, random_state=0).split(F):
            p[b] = gb().fit(F[a], y[a]).predict(F[b])
        by_step = ' '.join(f"{r2(y[steps == s], p[steps == s]):.2f}" for s in sorted(set(steps)))
        lo = np.zeros(len(y))
        for tool in sorted(set(tools)):
            m = tools == tool
            lo[m] = gb().fit(F[~m], y[~m]).predict(F[m])
        across = r2(y2, gb().fit(F, y).predict(F2))
        print(f"{name}: 5-fold R^2 {r2(y, p):.3f}, by step {by_step}; leave-one-tool-out {r2(y, lo):.3f}; "
              f"-> {test} {across:.3f}")


if __name__ == '__main__':
    if len(sys.argv) >= 4 and sys.argv[1] == 'classes':
        classes(sys.argv[2], sys.argv[3:])
    elif len(sys.argv) == 4 and sys.argv[1] == 'hidden':
        hidden(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
