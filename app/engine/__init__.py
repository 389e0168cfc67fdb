from app.engine._arrivals import arrival_cdf, arrival_pmf

__all__ = ["arrival_cdf", "arrival_pmf"]
