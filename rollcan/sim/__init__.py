"""The reference simulator: a non-linear plant, manoeuvres, sensors and CAN-log writing."""
