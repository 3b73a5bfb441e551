"""Evaluation: association, alignment, metrics (ATE, RPE, Table 2), consistency, report.

Import the modules themselves (``uavpose.eval.metrics``, ``uavpose.eval.report``, ...); this
package imports nothing, so the light modules do not pull in matplotlib or Jinja2.
"""
