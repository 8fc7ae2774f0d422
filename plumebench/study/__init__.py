"""The thesis study: experiments, statistics, reports and figures (glue over the stages)."""
