"""Driving characteristics: IDM parameters by GA with eTS-guided bounds, MOBIL incentives."""
