"""One module per firmware family, each a :class:`ground_station.links.flavour.FlavourStrategy`;
``ground_station.links.flavours`` registers them by HEARTBEAT autopilot type."""
