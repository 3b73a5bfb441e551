"""Readers and writers of the formats users have; each reader returns a :class:`uavpose.dataset.Dataset`."""
