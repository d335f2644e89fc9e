"""markerbench.running"""
