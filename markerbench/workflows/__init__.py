"""markerbench.workflows"""
