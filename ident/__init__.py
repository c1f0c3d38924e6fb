"""Identification: from datasets to friction and hysteresis models."""
