<?xml version="1.0" encoding="UTF-8"?>
<!-- Kabul patrol (illustrative, [PROP]): south to north through the western corridor between
     obstacles O3 and O4, then east along the northern edge; local (-2000, -4300),
     (-2300, -2000), (-2300, 500), (-1800, 2800), (0, 4200), (2500, 4300) m (lon/lat by the
     algorithms.md 5.4 formula). Two loiter zones of 450 m radius (the scenario's control
     loiter_radius_m) over targets T3 (south-west) and T1 (north-west). -->
<route xmlns="urn:uastb:route:1" name="Kabul west patrol" closed="false" speed_mps="30">
  <waypoint lon_deg="69.162356" lat_deg="34.498889" alt_m="1000"/>
  <waypoint lon_deg="69.159088" lat_deg="34.519622" alt_m="1000"/>
  <waypoint lon_deg="69.159088" lat_deg="34.542158" alt_m="1000" speed_mps="28"/>
  <waypoint lon_deg="69.164535" lat_deg="34.562892" alt_m="1000"/>
  <waypoint lon_deg="69.184143" lat_deg="34.575512" alt_m="1000"/>
  <waypoint lon_deg="69.211377" lat_deg="34.576413" alt_m="1000"/>
  <loiter lon_deg="69.162364" lat_deg="34.506098" radius_m="450" direction="ccw" duration_s="180"/>
  <loiter lon_deg="69.156899" lat_deg="34.569199" radius_m="450" direction="cw" duration_s="180"/>
</route>
