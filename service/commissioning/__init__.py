"""Commissioning an axis: identification from healthy logs (``identify``, its whole-log
least squares in ``least_squares``, the sensors' noise at rest in ``rest_noise``), the
standstill tests (``standstill``, settings in ``standstill_config``) and their analysis
(``standstill_analysis``, ``standstill_null``, ``standstill_types``; docs/standstill_tests.md),
and the axis profile they write (docs/commissioning.md).
Pure: samples in, estimates out; the runs over the bus are the composition root's."""
