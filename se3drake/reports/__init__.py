"""reports: markdown, figures and animations written from runs and studies. May import
core, blocks, loops, scenarios, run, studies.
"""
