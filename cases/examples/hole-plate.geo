// Plate with a central hole, meshed by icrit.model.geo.mesh_geo. Units: metres.
//
// A plate 20 mm wide (x from -10 mm to 10 mm) and 10 mm high (y from -5 mm to 5 mm) with a
// central circular hole of radius 1 mm. The annulus 1 mm <= r <= 3 mm around the hole is a
// surface of its own, so that a case can mesh it finer and let fractures start there; it shares
// its outer circle with the rest of the plate, so the two surfaces get one conforming mesh.
//
// Group names used by case files:
//   Physical Surface "zone"   the annulus 1 mm <= r <= 3 mm
//   Physical Surface "plate"  the rest of the plate
//   Physical Curve   "left"   x = -10 mm
//   Physical Curve   "right"  x = +10 mm
//   Physical Curve   "top"    y = +5 mm
//   Physical Curve   "bottom" y = -5 mm
//   Physical Curve   "hole"   the circle r = 1 mm
//
// No point carries a mesh size: the sizes come from mesh_geo's size and region_sizes.

mm = 1e-3;
half_width = 10 * mm;
half_height = 5 * mm;
r_hole = 1 * mm;
r_zone = 3 * mm;

// Outer rectangle, counter-clockwise from the lower-left corner.
Point(1) = {-half_width, -half_height, 0};
Point(2) = { half_width, -half_height, 0};
Point(3) = { half_width,  half_height, 0};
Point(4) = {-half_width,  half_height, 0};
Line(1) = {1, 2};   // bottom
Line(2) = {2, 3};   // right
Line(3) = {3, 4};   // top
Line(4) = {4, 1};   // left

// Centre and the two circles, each as four quarter arcs (a gmsh arc must be shorter than pi).
Point(5) = {0, 0, 0};
Point(6)  = { r_hole, 0, 0};
Point(7)  = {0,  r_hole, 0};
Point(8)  = {-r_hole, 0, 0};
Point(9)  = {0, -r_hole, 0};
Circle(5) = {6, 5, 7};
Circle(6) = {7, 5, 8};
Circle(7) = {8, 5, 9};
Circle(8) = {9, 5, 6};
Point(10) = { r_zone, 0, 0};
Point(11) = {0,  r_zone, 0};
Point(12) = {-r_zone, 0, 0};
Point(13) = {0, -r_zone, 0};
Circle(9)  = {10, 5, 11};
Circle(10) = {11, 5, 12};
Circle(11) = {12, 5, 13};
Circle(12) = {13, 5, 10};

Curve Loop(1) = {1, 2, 3, 4};
Curve Loop(2) = {9, 10, 11, 12};     // r = 3 mm, shared by both surfaces
Curve Loop(3) = {5, 6, 7, 8};        // r = 1 mm, the hole
Plane Surface(1) = {1, 2};           // the plate outside the annulus
Plane Surface(2) = {2, 3};           // the annulus

Physical Surface("plate") = {1};
Physical Surface("zone") = {2};
Physical Curve("left") = {4};
Physical Curve("right") = {2};
Physical Curve("top") = {3};
Physical Curve("bottom") = {1};
Physical Curve("hole") = {5, 6, 7, 8};
