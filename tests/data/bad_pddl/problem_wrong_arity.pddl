; Fault: the init fact (on box1) lacks the support.
(define (problem wrong-arity)
  (:domain rlgp-mobile-manipulation)
  (:objects box1 - movable table1 - table tray_red - tray)
  (:init (handempty)
         (on box1))
  (:goal (on box1 tray_red)))
