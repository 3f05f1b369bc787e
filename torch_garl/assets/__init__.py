"""Small files shipped with torch_garl (the default SOM)."""
