"""Arbitrary-precision references for the predictive arrival distribution (mpmath).

Two independent evaluations of ``P(c)``: the paper's closed form with mpmath's ``hyp2f1``
(which mpmath evaluates with its own transformations and precision control, but which can fail
to converge or, rarely, lose accuracy for large parameters), and the defining integral over the
customer fraction evaluated by mpmath's adaptive tanh-sinh quadrature at high precision.
"""

from __future__ import annotations

import mpmath as mp

DPS = 30


def closed_form(alpha: float, beta: float, a: float, b: float, horizon: float, c: int) -> float:
    """Eq. (customer_probability) of the paper, evaluated by mpmath at ``DPS`` digits."""
    with mp.workdps(DPS):
        al, be, aa, bb, t = (mp.mpf(float(v)) for v in (alpha, beta, a, b, horizon))
        z = t / be
        log_front = (
            mp.loggamma(al + c)
            - mp.loggamma(c + 1)
            - mp.loggamma(al)
            + mp.loggamma(aa + c)
            - mp.loggamma(aa)
            + mp.loggamma(aa + bb)
            - mp.loggamma(aa + bb + c)
        )
        value = mp.exp(log_front) * z**c * mp.hyp2f1(aa + c, al + c, aa + bb + c, -z)
        return float(value)


def integral(alpha: float, beta: float, a: float, b: float, horizon: float, c: int) -> float:
    """``integral_0^1 Beta(p; a, b) NegBin(c; alpha, p t / beta) dp`` by mpmath quadrature.

    Integrated in logit coordinates, split at the integrand's peak and at multiples of its
    width so that tanh-sinh sees smooth pieces, at ``DPS`` digits.
    """
    with mp.workdps(DPS):
        al, be, aa, bb, t = (mp.mpf(float(v)) for v in (alpha, beta, a, b, horizon))
        z = t / be
        big_a, big_g = aa + c, al + c

        def log_f(x: mp.mpf) -> mp.mpf:
            log_s = -mp.log1p(mp.exp(-x))
            log_1ms = -mp.log1p(mp.exp(x))
            return big_a * log_s + bb * log_1ms - big_g * mp.log1p(z * mp.exp(log_s))

        # Peak: the root in (0, 1) of z(alpha-a-b) p^2 + (z(a-alpha) - a-b-c) p + (a+c) = 0.
        q2, q1, q0 = z * (al - aa - bb), z * (aa - al) - (aa + bb + c), aa + c
        p = 2 * q0 / (mp.sqrt(q1 * q1 - 4 * q2 * q0) - q1)
        x0 = mp.log(p) - mp.log1p(-p)
        sy = p * (1 - p)
        curv = (big_a + bb) * sy + big_g * z * sy * (1 - 2 * p - z * p * p) / (1 + z * p) ** 2
        width = 1 / mp.sqrt(curv)
        top = log_f(x0)
        cuts = [x0 + k * width for k in range(-48, 49, 6)]
        value = mp.quad(lambda x: mp.exp(log_f(x) - top), [-mp.inf, *cuts, mp.inf])
        log_const = (
            mp.loggamma(big_g)
            - mp.loggamma(al)
            - mp.loggamma(c + 1)
            + c * mp.log(z)
            - (mp.loggamma(aa) + mp.loggamma(bb) - mp.loggamma(aa + bb))
        )
        return float(mp.exp(log_const + top) * value)
