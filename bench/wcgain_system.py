"""The wcgain benchmark system of bench_mu_speed.py and bench_proof_speed.py (4 states, 3 real
parameters): two lightly damped second-order sections in series, uncertain damping and stiffness.
Imports inside the function: bench_proof_speed calls it after choosing which qcar tree to import."""


def two_sections():
    """G = 1 / ((s^2 + c1 s + k1)(s^2 + 0.3 s + k2)) as an uncertain system."""
    import control as ct

    from qcar.robust import feedback, ureal

    integ = ct.tf(1, [1, 0])
    c1, k1, k2 = ureal("c1", 0.4, percent=30), ureal("k1", 1.0, percent=20), ureal("k2", 4.0, percent=20)
    return feedback(integ * feedback(integ, c1), k1) * feedback(integ * feedback(integ, 0.3), k2)
