"""Bring your own area: a GeoTIFF in UTM, planned on, flown as a mission and exported for a ground station."""
