"""Commissioning an axis: identification from healthy logs (``identify``, its whole-log
least squares in ``least_squares``, the sensors' noise at rest in ``rest_noise``), the
standstill tests and their analysis, and the axis profile they write (docs/commissioning.md).
Pure: samples in, estimates out; the runs over the bus are the composition root's."""
