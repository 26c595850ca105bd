"""Exporters: what other avatar tools read (Rhubarb Lip Sync mouth cues, timelines, video files)."""
