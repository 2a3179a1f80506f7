"""Estimator: detections to tracks (Kalman filters, gating, association, track life cycle, metrics)."""
