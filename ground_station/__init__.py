"""SkyRelay ground station: vehicle links, live mission executor, tlogs, MQTT."""
