"""Fault injection: crashes, corruption, a full disk, read-only storage, for every command."""
