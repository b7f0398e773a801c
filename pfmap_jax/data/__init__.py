"""The data layer: track-file readers and writers, frame rates, and the bundled ETH/UCY copy (``eth_ucy/``)."""
