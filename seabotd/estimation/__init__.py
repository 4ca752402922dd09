"""Estimation: depth from pressure and the EKF of paper eq. 18."""
