"""Collectors: the trainer uses TorchRL's own (``Collector``, ``MultiSyncCollector``)."""
