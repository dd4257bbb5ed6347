"""Reading stored sessions into tidy tables; metrics, statistics, charts and the report."""
