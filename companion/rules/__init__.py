"""The rules aircraft are judged and kept apart by: separation between
tracks on one clock (separation.py), DO-365 well clear (well_clear.py),
14 CFR 91.113 right of way (right_of_way.py)."""
