"""The airspace around a field: airports and runways, the wind's runway, the FAA
traffic pattern and its reference paths (airport.py), the route a path is
flown along (route.py, refpath.py), arrivals from the ring around the field
(arrivals.py)."""
