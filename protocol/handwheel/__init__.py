"""Handwheel drivers: one interface (`base.Handwheel`), several implementations."""
