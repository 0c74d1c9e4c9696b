"""lab: a zenoh-distributed control laboratory for the MMP mini excavator."""

__version__ = "0.1.0"
