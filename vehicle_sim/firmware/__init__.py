"""One module per simulated firmware, each a :class:`vehicle_sim.flavour.Flavour`;
``vehicle_sim.flavours`` registers them."""
