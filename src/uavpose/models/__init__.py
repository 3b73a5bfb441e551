"""Measurement models, one per file. Each is pure: ``(state, measurement, calib) -> (r, H, R)``,
fed to the one :meth:`uavpose.filter.eskf.Eskf.update`."""
