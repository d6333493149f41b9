"""Writes tests/fixtures/svm-reference.json: a fixed two-class data set, and what
scikit-learn's SVC (libsvm) makes of it, for the SVM unit test to compare against.

    python3 -m venv /tmp/skl && /tmp/skl/bin/pip install scikit-learn
    /tmp/skl/bin/python scripts/svm_reference.py
"""
import json
import numpy as np
import sklearn
from sklearn.svm import SVC

rng = np.random.default_rng(2026)
# Two interleaved half moons with noise, 120 points, in 3-D (third dimension noise).
n = 60
t = rng.uniform(0, np.pi, n)
a = np.stack([np.cos(t), np.sin(t), rng.normal(0, 0.3, n)], 1)
b = np.stack([1 - np.cos(t), 0.5 - np.sin(t), rng.normal(0, 0.3, n)], 1)
x = np.vstack([a, b]) + rng.normal(0, 0.15, (2 * n, 3))
y = np.array([0] * n + [1] * n)
grid = rng.uniform(-1.5, 2.5, (50, 3))
cases = []
for c, gamma in [(1.0, 0.5), (10.0, 2.0)]:
    m = SVC(C=c, gamma=gamma, kernel="rbf", tol=1e-6, shrinking=False).fit(x, y)
    cases.append({
        "c": c,
        "gamma": gamma,
        "support_count": int(m.support_.size),
        "decision": m.decision_function(grid).round(8).tolist(),
    })
json.dump({
    "generator": f"scikit-learn {sklearn.__version__} SVC via scripts/svm_reference.py",
    "x": x.round(8).tolist(),
    "positive": (y == 1).tolist(),
    "at": grid.round(8).tolist(),
    "cases": cases,
}, open("tests/fixtures/svm-reference.json", "w"), indent=None)
