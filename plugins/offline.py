"""IID-Offline: the upper bound. At phase i it trains on the shuffled union of experiences
0..i (from the model of phase i-1), the one strategy that declares it reads earlier data."""

from nicag.cl import Strategy


class IIDOffline(Strategy):
    """Joint training on every experience seen so far; validation on their union too."""

    trains_on_union = True
