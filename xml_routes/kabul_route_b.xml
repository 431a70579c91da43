<?xml version="1.0" encoding="UTF-8"?>
<!-- Kabul formation route B (algorithms.md 5.4 set B, [PROP]): egress east to west along the
     southern corridor, local (4500, -4000), (1500, -3800), (-1500, -3300), (-4500, -2800) m,
     flown by the 5.3 triangle of six UAVs. -->
<route xmlns="urn:uastb:route:1" name="Kabul route B" closed="false" speed_mps="30">
  <waypoint lon_deg="69.23316" lat_deg="34.50159" alt_m="1000"/>
  <waypoint lon_deg="69.20048" lat_deg="34.50340" alt_m="1000"/>
  <waypoint lon_deg="69.16780" lat_deg="34.50790" alt_m="1000"/>
  <waypoint lon_deg="69.13512" lat_deg="34.51241" alt_m="1000"/>
  <formation ref="triangle6"/>
</route>
