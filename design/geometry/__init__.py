"""The one home of polygon and polytope operations (H/V forms, clipping, minimal representations)."""
