; Fault: the goal puts box1 'on' a drawer; 'on' needs a surface (table or tray), a drawer takes 'in'.
(define (problem type-mismatch)
  (:domain rlgp-mobile-manipulation)
  (:objects box1 - movable table1 - table drawer - drawer)
  (:init (handempty) (on box1 table1) (closed drawer))
  (:goal (on box1 drawer)))
