"""Conformance suite: our codecs against the real FlightGear 2020.3 (marker ``flightgear``)."""
